"""apprentice: construction robots that learn motion sequences from co-workers.

The pure core (scene, knowledge, sequencing, primitives, site.model) imports no
server, CLI or simulation backend; heavy dependencies load lazily at the edges.
docs/architecture.md is the map of the package.
"""

__version__ = "0.1.0"
