"""The cell's physical model: the devices, tools, table, stacks and boards as MuJoCo MJCF.

:mod:`.model` builds a site's :class:`~.model.CellModel` (the entry point);
:mod:`.geometry` holds sizes, densities, masses, arm geometry and limits; :mod:`.robots`
and :mod:`.scene` write the MJCF of the devices and of everything else; :mod:`.mjcf` is
the XML writer; :mod:`.frames` converts poses to and from MuJoCo's matrices and
quaternions. The MuJoCo twin, the planner, the ROS 2 cell and the operator app's 3D
view all read the same model.
"""
