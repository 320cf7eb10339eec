"""Site files: the shipped examples load, with their counts, reachable poses and approaches."""

from __future__ import annotations

import pytest

from apprentice.primitives import default_registry
from apprentice.scene.pose import Pose
from apprentice.site.model import Component, Device, Site, Units
from site_samples import EXAMPLES, PI, SITES, example


# --------------------------------------------------------------------------- examples
def test_examples_symlink_points_into_the_package() -> None:
    assert (EXAMPLES / "sheathing.yaml").is_file()
    assert EXAMPLES.resolve() == (EXAMPLES.parent / "src/apprentice/data/examples").resolve()
    for name in ("teacher-case-studies.yaml", "teacher-wooden-frame.yaml", "README.md"):
        assert (EXAMPLES / name).is_file()


@pytest.mark.parametrize("name", SITES)
def test_example_loads_in_metres(name: str) -> None:
    site = example(name)
    assert site.units == Units("m", "rad")
    assert site.source == str(EXAMPLES / f"{name}.yaml")
    assert site.targets and site.materials


def methods_of(site: Site, target: str) -> list[str]:
    return [c.method or "" for c in site.instances_of(target)]


def test_sheathing_counts() -> None:
    site = example("sheathing")
    assert site.name == "Exterior wall sheathing"
    assert [d.name for d in site.cell] == ["handling-arm", "tool-arm", "cnc"]
    (panel,) = site.targets
    assert panel.type == "osb-sheathing" and panel.connection == ("nailing",)
    assert len(panel.poses) == 3
    assert methods_of(site, panel.name) == ["nailing"] * 4
    (material,) = site.materials
    assert material.type == panel.type and len(material.poses) == 2
    assert all(len(c.poses) == 1 for c in site.instances_of(panel.name))


def test_drywall_counts() -> None:
    site = example("drywall")
    (board,) = site.targets
    assert board.type == "gypsum-board" and board.connection == ("screwing",)
    assert methods_of(site, board.name) == ["screwing"] * 4
    assert len(site.materials) == 1


def test_timber_counts() -> None:
    site = example("timber")
    (stud,) = site.targets
    assert stud.type == "stud-2x4"
    assert stud.processing_m == ("cutting", "drilling")
    assert stud.connection == ("screwing",)
    found = methods_of(site, stud.name)
    assert (found.count("cutting"), found.count("drilling"), found.count("screwing")) == (1, 4, 4)
    families = {c.method: c.family for c in site.instances_of(stud.name)}
    assert families == {"cutting": "processing", "drilling": "processing", "screwing": "connection"}
    assert "four" in (EXAMPLES / "timber.yaml").read_text().lower()


def test_wooden_frame_counts() -> None:
    site = example("wooden_frame")
    assert site.name == "Wooden frame"
    (robot,) = site.cell
    assert robot.name == "kr120"
    assert robot.primitives == ("Reach", "Grasp", "Release", "Withdraw", "Nail")
    assert robot.end_effectors == ("vacuum-gripper", "nail-gun")
    assert [t.order for t in site.targets] == [1, 2, 3, 4, 5]
    assert [len(site.instances_of(t.name, "nailing")) for t in site.targets] == [0, 0, 8, 8, 8]
    assert [t.connection for t in site.targets] == [(), ()] + [("nailing",)] * 3
    assert len(site.materials) == 5
    assert {c.type for c in site.components if c.family == "workpiece"} == {"stud-2x4"}
    # "four on each side": four nails over each of the two base studs
    base_y = [t.pose.y for t in site.targets[:2]]
    for top in site.targets[2:]:
        for y in base_y:
            near = [n for n in site.instances_of(top.name) if abs(n.pose.y - y) < 0.0445]
            assert len(near) == 4


def executing_device(site: Site, component_name: str) -> Device:
    component = site.component(component_name)
    if component.family == "workpiece":
        return site.devices_with("Grasp")[0]
    method = default_registry().method(component.method or "")
    needed = ("Reach", *method.motions, "Withdraw")
    return next(d for d in site.cell if all(p in d.primitives for p in needed))


def executed_poses(site: Site, component: Component) -> list[Pose]:
    """Where the device goes: material-preparation indicators are given on the
    installed target and carried onto the material (held at its grip pose)."""
    if component.family != "processing":
        return list(component.poses)
    method = default_registry().method(component.method or "")
    if method.operation != "material_processing":
        return list(component.poses)
    target = site.component(component.parent or "")
    material = next(m for m in site.materials if m.type == target.type)
    return [material.pose.compose(p.relative_to(target.pose)) for p in component.poses]


@pytest.mark.parametrize("name", SITES)
def test_every_pose_is_reachable(name: str) -> None:
    site = example(name)
    for component in site.components:
        device = executing_device(site, component.name)
        for index, pose in enumerate(executed_poses(site, component)):
            where = f"{component.name} pose[{index}] by {device.name}"
            assert pose.distance_to(device.base) <= 2.5, where
            assert pose.z >= 0.2, where
        for pose in component.poses:
            assert (pose.roll, pose.pitch) == (0.0, PI), component.name  # tool down


@pytest.mark.parametrize("name", SITES)
def test_pose_sequences_approach_from_above(name: str) -> None:
    site = example(name)
    for component in site.components:
        if component.family != "workpiece":
            continue
        assert len(component.poses) == (3 if component.is_target else 2)
        heights = [p.z for p in component.poses]
        assert heights == sorted(heights, reverse=True)
        assert all(p.position[:2] == component.pose.position[:2] for p in component.poses)


def test_timber_holes_line_up_with_screws_and_lie_on_the_stock() -> None:
    site = example("timber")
    (stud,) = site.targets
    assert len(site.materials) == 1
    holes = site.instances_of(stud.name, "drilling")
    screws = site.instances_of(stud.name, "screwing")
    for hole, screw in zip(holes, screws, strict=True):
        assert hole.pose.position == screw.pose.position
    # on the rack the stock lies along y at x = -0.2, from y = 0.6 to 3.05, top z = 0.538
    for instance in site.instances_of(stud.name):
        if instance.family != "processing":
            continue
        (on_rack,) = executed_poses(site, instance)
        assert abs(on_rack.x + 0.2) <= 0.0445 + 1e-9, instance.name
        assert 0.6 <= on_rack.y <= 3.05, instance.name
        assert on_rack.z == pytest.approx(0.538, abs=1e-9), instance.name
    (cut,) = site.instances_of(stud.name, "cutting")
    assert executed_poses(site, cut)[0].y == pytest.approx(3.0, abs=1e-9)  # a 50 mm offcut
