"""ROS 2 edge: reach a real cell (``--twin ros2``) and be one (``apprentice ros2 cell``).

Nothing in the core imports this package; rclpy is imported only by the modules
that talk ROS 2 (``node``, ``cell``, ``apprentice.ros2.twin``), through
:func:`require_rclpy`, which names the ``[ros]`` extra when rclpy is missing.
"""

from __future__ import annotations

import sys
from pathlib import Path
from types import ModuleType

from apprentice.errors import ApprenticeError


class Ros2Unavailable(ApprenticeError):
    """rclpy cannot be imported here."""


class SensingError(ApprenticeError):
    """The cell went silent: a pose or joint-state topic stopped (or never started)."""


def require_rclpy() -> ModuleType:
    """``rclpy``, or a clear error saying how to get it."""
    try:
        import rclpy
    except ImportError as exc:
        text = str(exc)
        if "cannot open shared object" in text or "failed to be imported" in text:
            lib = Path(sys.prefix) / "lib"
            raise Ros2Unavailable(
                f"rclpy is installed but its C libraries are not found ({text.splitlines()[0]}); "
                f"start Python with LD_LIBRARY_PATH={lib} (the ros-jazzy pip wheels do this "
                "themselves through ros_wheels_bootstrapper.pth when Python starts from their "
                "venv), or `source /opt/ros/jazzy/setup.bash`"
            ) from None
        raise Ros2Unavailable(
            "the ROS 2 twin needs rclpy: pip install 'apprentice[ros]' "
            "(ROS 2 Jazzy from PyPI), or `source /opt/ros/jazzy/setup.bash` for a system ROS 2"
        ) from None
    module: ModuleType = rclpy  # typed when rclpy ships stubs, Any when it does not
    return module


def rclpy_available() -> str | None:
    """None when rclpy imports, else the reason it does not."""
    try:
        require_rclpy()
    except Ros2Unavailable as exc:
        return str(exc)
    return None


__all__ = ["Ros2Unavailable", "SensingError", "rclpy_available", "require_rclpy"]
