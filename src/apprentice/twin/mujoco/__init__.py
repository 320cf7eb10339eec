"""The MuJoCo twin: the cell under physics (``--twin mujoco``).

:mod:`.backend` is :class:`~.backend.MujocoTwin` (set-up, planning, execution), built
from :mod:`.state`, :mod:`.sensing` (board poses: truth or ArUco :mod:`.markers`),
:mod:`.grasp` (suction cups and the vacuum's weld) and :mod:`.servo` (the servo loop
that follows a planned trajectory). :mod:`.snapshot` renders the cell offscreen.
Importing this package does not import MuJoCo; its modules do.
"""
