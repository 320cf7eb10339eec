"""Every registered primitive and method runs; users extend the registry without the core."""

from __future__ import annotations

import pytest

from apprentice.errors import UnknownNameError
from apprentice.jobs.run import run_site
from apprentice.knowledge import open_kb
from apprentice.primitives import BottomCell, Method, Primitive, default_registry
from apprentice.primitives.registry import builtin_registry
from apprentice.scene.pose import Pose
from apprentice.sequencing.teacher import teacher_from_mapping
from apprentice.site.model import Component, Device, Noise, Simulation, Site
from apprentice.twin.base import MotionRequest
from apprentice.twin.kinematic import KinematicTwin

from builders import TWO_ARMS_AND_CNC, approach, case_teacher

PI = 3.141592653589793


def test_table8_and_extras_are_registered() -> None:
    registry = builtin_registry()
    motions = {p.name for p in registry.primitives() if p.kind == "motion"}
    reasoning = {p.name for p in registry.primitives() if p.kind == "reasoning"}
    assert {"Reach", "Grasp", "Release", "Withdraw", "Nail", "Screw", "Cut", "Drill"} <= motions
    assert {"Caulk", "Paint"} <= motions
    assert {
        "start_connection",
        "start_material_processing",
        "start_nailing",
        "start_screwing",
        "start_cutting",
        "start_drilling",
        "return_upper_layer",
        "start_finishing",
    } <= reasoning
    irreversible = {p.name for p in registry.primitives() if p.irreversible}
    assert irreversible == {"Nail", "Screw", "Cut", "Drill", "Caulk", "Paint"}
    assert registry.primitive("Reach").roles == ("material", "target", "indicator")


def test_unknown_names_list_the_valid_ones() -> None:
    with pytest.raises(UnknownNameError, match=r"valid: .*'Grasp'"):
        default_registry().primitive("Grab")
    with pytest.raises(UnknownNameError, match="'nailing'"):
        default_registry().method("hammering")


@pytest.mark.parametrize(
    "primitive", [p.name for p in builtin_registry().primitives() if p.kind == "motion"]
)
def test_every_motion_primitive_plans_and_executes(primitive: str) -> None:
    site = Site(
        "one",
        (
            Component(
                "w",
                "workpiece",
                approach(1.0, 0, 0.8),
                layer="target",
                type="t",
                order=1,
                connection=("nailing",),
            ),
            Component("m", "workpiece", approach(0, 1, 0.3), layer="material", type="t"),
            Component(
                "i", "connection", (Pose(1.0, 0.2, 0.81, 0, PI, 0),), parent="w", method="nailing"
            ),
        ),
        (
            Device(
                "all",
                "arm",
                tuple(p.name for p in builtin_registry().primitives() if p.kind == "motion"),
            ),
        ),
    )
    twin = KinematicTwin()
    twin.setup(site)
    pose = twin.sense().pose("i")
    # bring the tool to the instance first so that tool motions act on it
    twin.execute(twin.plan(MotionRequest("Reach", "all", "w", (pose,), "i", "i", "indicator")))
    request = MotionRequest(primitive, "all", "w", (pose,), "i", "i", "indicator", "nailing")
    outcome = twin.execute(twin.plan(request))
    if primitive in ("Grasp", "Release"):
        assert not outcome.success  # nothing to grasp at a nail; nothing held
    else:
        assert outcome.success, outcome.message


FINISHING_TEACHER = {
    "upper": [
        "Reach(material)",
        "Grasp",
        "Reach(target)",
        "start_connection",
        "Release",
        "Withdraw",
        "start_finishing",
    ],
    "first": {"connection": ["caulking", "nailing"]},
    "operations": {
        "nailing": ["Reach(indicator)", "Nail", "Withdraw"],
        "caulking": ["Reach(indicator)", "Caulk", "Withdraw"],
        "painting": ["Reach(indicator)", "Paint", "Withdraw"],
    },
}


def test_every_builtin_method_runs_end_to_end() -> None:
    cell = (
        *TWO_ARMS_AND_CNC[:1],
        Device(
            "tool-arm",
            "arm",
            ("Reach", "Withdraw", "Nail", "Caulk", "Paint"),
            base=Pose(1.2, 0.8, 0),
        ),
    )
    components = [
        Component(
            "trim-1",
            "workpiece",
            approach(1.2, 0, 0.85),
            layer="target",
            type="trim",
            order=1,
            connection=("nailing", "caulking"),
            processing_t=("painting",),
        ),
        Component("trim-stock", "workpiece", approach(0, 1.2, 0.3), layer="material", type="trim"),
        Component(
            "bead-1",
            "connection",
            (Pose(1.0, 0, 0.86, 0, PI, 0),),
            parent="trim-1",
            method="caulking",
        ),
        Component(
            "nail-1",
            "connection",
            (Pose(1.3, 0, 0.86, 0, PI, 0),),
            parent="trim-1",
            method="nailing",
        ),
        Component(
            "nail-2",
            "connection",
            (Pose(1.4, 0, 0.86, 0, PI, 0),),
            parent="trim-1",
            method="nailing",
        ),
        Component(
            "coat-1",
            "processing",
            (Pose(1.2, 0, 0.87, 0, PI, 0),),
            parent="trim-1",
            method="painting",
        ),
    ]
    site = Site("trim", tuple(components), cell)
    teacher = teacher_from_mapping(FINISHING_TEACHER, file="t")
    report = run_site(site, teacher, open_kb(None)).report()
    assert report["total"]["steps"] > 0
    # the timber example covers cutting, drilling and screwing
    timber = run_site(__import__("builders").timber_site(), case_teacher(), open_kb(None))
    assert timber.report()["total"]["steps"] == 56


def test_custom_primitives_and_bottom_array_without_editing_the_core() -> None:
    registry = builtin_registry()
    registry.register(Primitive("Flatten", "motion"))
    registry.register(Primitive("Staple", "motion", irreversible=True))
    registry.register_method(
        Method(
            "underlayment",
            "connection",
            4,
            "Staple",
            cells=(
                BottomCell("TR", "reach"),
                BottomCell("TF", "motion", "Flatten"),
                BottomCell("TA", "motion", "Staple", 4),
                BottomCell("RR", "withdraw"),
            ),
        )
    )
    cell = (
        TWO_ARMS_AND_CNC[0],
        Device(
            "floor-arm", "arm", ("Reach", "Withdraw", "Flatten", "Staple"), base=Pose(1.2, 0.8, 0)
        ),
    )
    components = [
        Component(
            "sheet-1",
            "workpiece",
            approach(1.2, 0, 0.3),
            layer="target",
            type="sheet",
            order=1,
            connection=("underlayment",),
        ),
        Component(
            "sheet-stock", "workpiece", approach(0, 1.2, 0.3), layer="material", type="sheet"
        ),
        *(
            Component(
                f"staple-{i}",
                "connection",
                (Pose(1.0 + 0.1 * i, 0, 0.31, 0, PI, 0),),
                parent="sheet-1",
                method="underlayment",
            )
            for i in range(3)
        ),
    ]
    teacher = teacher_from_mapping(
        {
            "upper": [
                "Reach(material)",
                "Grasp",
                "Reach(target)",
                "start_connection",
                "Release",
                "Withdraw",
            ],
            "operations": {"underlayment": ["Reach(indicator)", "Flatten", "Staple", "Withdraw"]},
        },
        file="t",
        registry=registry,
    )
    records = []
    run_site(
        Site("floor", tuple(components), cell),
        teacher,
        open_kb(None),
        registry=registry,
        observers=[lambda e: records.append(getattr(e, "record", None))],
    )
    bottom = [r for r in records if r is not None and r.session == "C"]
    assert [r.sda for r in bottom[:5]] == [
        "TR=1,TF=1,TA=4,RR=1",
        "TF=1,TA=4,RR=1",
        "TA=4,RR=1",
        "RR=1",
        "0",
    ]
    # the second staple is learned: four decisions, then the default return
    assert [r.decided_by for r in bottom[5:10]] == ["learned"] * 4 + ["default"]


def test_detection_noise_within_tolerance_keeps_the_counts() -> None:
    from builders import panel_site

    quiet = run_site(panel_site(), case_teacher(), open_kb(None)).report()["total"]
    noisy_site = panel_site(noise=Noise(position=0.0005, orientation=0.0002))
    assert noisy_site.simulation.noise.position > 0
    noisy = run_site(noisy_site, case_teacher(), open_kb(None)).report()["total"]
    assert noisy == quiet
    assert Simulation().noise == Noise()
