"""Scene state: poses, the At relation and the Scene Distance Arrays (SDA = GSA - CSA)."""
