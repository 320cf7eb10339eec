"""The sections of a site file: a decoded mapping -> :class:`~apprentice.site.model.Site`.

:class:`_Parser` walks the top level, the units, the tolerances, the cell (devices and
their ROS 2 interfaces), the components (obstacles among them) and the simulation, in
the file's units, and raises an InputError at the first problem. It checks each entry
on its own; references between entries are :mod:`~apprentice.site.file.checks`' job.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from types import MappingProxyType

from apprentice.scene.at import DEFAULT_TOLERANCE, Tolerance
from apprentice.scene.pose import Pose
from apprentice.site.file.schema import (
    _COMPONENT_KEYS,
    _DEFAULT_FAULT_OFFSET,
    _DEFAULT_WITHDRAW,
    _DEVICE_KEYS,
    _FAULT_KEYS,
    _FAULT_KINDS,
    _IDENTITY,
    _METHOD_TOLERANCE_KEYS,
    _NOISE_KEYS,
    _OBSTACLE_KEYS,
    _OPERATION_FIELDS,
    _ROS2_KEYS,
    _ROS2_TOOL_KEYS,
    _ROS_NAME,
    _SHAPE_KEYS,
    _SIMULATION_KEYS,
    _SITE_KEYS,
    _TOLERANCE_KEYS,
    _UNITS_KEYS,
)
from apprentice.site.file.values import _describe, _is_list, _join, _Values
from apprentice.site.model import (
    ANGLE_UNITS,
    DEVICE_KINDS,
    FAMILIES,
    LAYERS,
    LENGTH_UNITS,
    OBSTACLE_FAMILY,
    OBSTACLE_KINDS,
    ROS2_SERVICES,
    Component,
    Device,
    Fault,
    Noise,
    Obstacle,
    Ros2Interface,
    Ros2Tool,
    Simulation,
    Site,
    Units,
)


class _Parser(_Values):
    """Turns a decoded mapping into a :class:`Site`, raising at the first problem."""

    def __init__(self, source: str) -> None:
        super().__init__(source)
        self.obstacles: list[Obstacle] = []

    # -- sections -----------------------------------------------------------------
    def site(self, data: object) -> Site:
        top = self.mapping(
            data,
            _SITE_KEYS,
            ("name", "cell", "components"),
            component=None,
            field="",
            what="a mapping with name, cell and components",
        )
        name = self.text(top["name"], component=None, field="name")
        if top.get("units") is not None:
            self.units = self.parse_units(top["units"])
        tolerance, method_tolerances = self.parse_tolerance(top.get("tolerance"))
        cell = self.parse_cell(top["cell"])
        components = self.parse_components(top["components"])
        simulation = self.parse_simulation(top.get("simulation"))
        return Site(
            name=name,
            components=components,
            cell=cell,
            tolerance=tolerance,
            method_tolerances=MappingProxyType(method_tolerances),
            units=self.units,
            simulation=simulation,
            source=self.source,
            obstacles=tuple(self.obstacles),
        )

    def parse_units(self, value: object) -> Units:
        units = self.mapping(value, _UNITS_KEYS, component=None, field="units")
        length = self.choice(
            units.get("length", "m"),
            tuple(LENGTH_UNITS),
            "length unit",
            component=None,
            field="units.length",
        )
        angle = self.choice(
            units.get("angle", "rad"),
            tuple(ANGLE_UNITS),
            "angle unit",
            component=None,
            field="units.angle",
        )
        return Units(length, angle)

    def parse_tolerance(self, value: object) -> tuple[Tolerance, dict[str, Tolerance]]:
        if value is None:
            return DEFAULT_TOLERANCE, {}
        tol = self.mapping(value, _TOLERANCE_KEYS, component=None, field="tolerance")
        ls, ang = self.units.length_scale, self.units.angle_scale
        position = DEFAULT_TOLERANCE.position
        orientation = DEFAULT_TOLERANCE.orientation
        if "position" in tol:
            position = self.positive(tol["position"], component=None, field="tolerance.position")
            position *= ls
        if "orientation" in tol:
            orientation = self.positive(
                tol["orientation"], component=None, field="tolerance.orientation"
            )
            orientation *= ang
        site_tolerance = Tolerance(position, orientation)
        per_method: dict[str, Tolerance] = {}
        methods = tol.get("methods")
        if methods is not None:
            if not isinstance(methods, Mapping):
                self.fail(
                    f"expected a mapping method -> {{position, orientation}}, got "
                    f"{_describe(methods)}",
                    field="tolerance.methods",
                )
            for method, entry in methods.items():
                where = f"tolerance.methods.{method}"
                item = self.mapping(entry, _METHOD_TOLERANCE_KEYS, component=None, field=where)
                m_pos, m_ori = site_tolerance.position, site_tolerance.orientation
                if "position" in item:
                    m_pos = self.positive(
                        item["position"], component=None, field=where + ".position"
                    )
                    m_pos *= ls
                if "orientation" in item:
                    m_ori = self.positive(
                        item["orientation"], component=None, field=where + ".orientation"
                    )
                    m_ori *= ang
                per_method[str(method)] = Tolerance(m_pos, m_ori)
        return site_tolerance, per_method

    def parse_cell(self, value: object) -> tuple[Device, ...]:
        if not _is_list(value):
            self.fail(f"expected a list of devices, got {_describe(value)}", field="cell")
        if not value:
            self.fail("the cell needs at least one device", field="cell")
        return tuple(self.parse_device(entry, index) for index, entry in enumerate(value))

    def parse_device(self, value: object, index: int) -> Device:
        prefix = f"cell[{index}]"
        raw_name = value.get("name") if isinstance(value, Mapping) else None
        who = raw_name if isinstance(raw_name, str) and raw_name.strip() else None
        entry = self.mapping(
            value, _DEVICE_KEYS, ("name", "kind", "primitives"), component=who, field=prefix
        )
        name = self.text(entry["name"], component=who, field=f"{prefix}.name")
        kind = self.choice(
            entry["kind"], DEVICE_KINDS, "device kind", component=name, field=f"{prefix}.kind"
        )
        primitives = self.names(entry["primitives"], component=name, field=f"{prefix}.primitives")
        if not primitives:
            self.fail(
                "a device needs at least one primitive",
                component=name,
                field=f"{prefix}.primitives",
            )

        def single(key: str) -> Pose | None:
            raw = entry.get(key)
            if raw is None:
                return None
            return self.pose(raw, component=name, field=f"{prefix}.{key}")

        base = single("base") or _IDENTITY
        home = single("home")
        tcp_offset = single("tcp_offset") or _IDENTITY
        reach = None
        if entry.get("reach") is not None:
            reach = self.length(entry["reach"], component=name, field=f"{prefix}.reach")
        withdraw = _DEFAULT_WITHDRAW
        if entry.get("withdraw_distance") is not None:
            withdraw = self.length(
                entry["withdraw_distance"], component=name, field=f"{prefix}.withdraw_distance"
            )
        end_effectors = self.names(
            entry.get("end_effectors"), component=name, field=f"{prefix}.end_effectors"
        )
        model = self.optional_text(entry.get("model"), component=name, field=f"{prefix}.model")
        ros2 = None
        if entry.get("ros2") is not None:
            ros2 = self.parse_ros2(entry["ros2"], name, f"{prefix}.ros2")
        try:
            return Device(
                name=name,
                kind=kind,  # type: ignore[arg-type]
                primitives=primitives,
                base=base,
                home=home,
                tcp_offset=tcp_offset,
                reach=reach,
                withdraw_distance=withdraw,
                end_effectors=end_effectors,
                model=model,
                ros2=ros2,
            )
        except (TypeError, ValueError) as exc:
            self.fail(_strip_prefix(str(exc), f"device {name}: "), component=name, field=prefix)

    def parse_ros2(self, value: object, name: str, where: str) -> Ros2Interface:
        entry = self.mapping(value, _ROS2_KEYS, component=name, field=where)

        def ros_name(raw: object, field: str) -> str:
            text = self.text(raw, component=name, field=field)
            if not _ROS_NAME.match(text) or "__" in text:
                self.fail(
                    f"{text!r} is not a ROS 2 name (letters, digits, '_' and '/')",
                    component=name,
                    field=field,
                )
            return text

        topic = None
        if entry.get("trajectory_topic") is not None:
            topic = ros_name(entry["trajectory_topic"], f"{where}.trajectory_topic")
        services: dict[str, str] = {}
        raw_services = entry.get("services")
        if raw_services is not None:
            mapping = self.mapping(
                raw_services, ROS2_SERVICES, component=name, field=f"{where}.services"
            )
            for action, raw in mapping.items():
                services[action] = ros_name(raw, f"{where}.services.{action}")
        tools: dict[str, Ros2Tool] = {}
        raw_tools = entry.get("tools")
        if raw_tools is not None:
            mapping = self.mapping(raw_tools, ROS2_SERVICES, component=name, field=f"{where}.tools")
            for action, raw in mapping.items():
                tools[action] = self.parse_ros2_tool(raw, name, f"{where}.tools.{action}", ros_name)
        joints = self.names(entry.get("joint_names"), component=name, field=f"{where}.joint_names")
        per_joint: dict[str, tuple[float, ...]] = {}
        for key in ("joint_offsets", "joint_signs"):
            raw = entry.get(key)
            if raw is None:
                per_joint[key] = ()
                continue
            if not _is_list(raw):
                self.fail(
                    f"expected a list of 6 numbers, got {_describe(raw)}",
                    component=name,
                    field=f"{where}.{key}",
                )
            per_joint[key] = tuple(
                self.number(v, component=name, field=f"{where}.{key}[{i}]")
                for i, v in enumerate(raw)
            )
        numbers: dict[str, float | None] = {}
        for key in ("goal_tolerance", "goal_time"):
            raw = entry.get(key)
            numbers[key] = (
                None if raw is None else self.positive(raw, component=name, field=f"{where}.{key}")
            )
        try:
            return Ros2Interface(
                trajectory_topic=topic,
                joint_names=joints,
                services=MappingProxyType(services),
                goal_tolerance=numbers["goal_tolerance"],
                goal_time=numbers["goal_time"],
                tools=MappingProxyType(tools),
                joint_offsets=per_joint["joint_offsets"],
                joint_signs=per_joint["joint_signs"],
            )
        except ValueError as exc:
            self.fail(str(exc), component=name, field=where)

    def parse_ros2_tool(
        self, value: object, name: str, where: str, ros_name: Callable[[object, str], str]
    ) -> Ros2Tool:
        entry = self.mapping(value, _ROS2_TOOL_KEYS, component=name, field=where)
        kinds = [k for k in ("service", "gpio", "digital_output") if k in entry]
        if len(kinds) != 1:
            self.fail(
                "needs exactly one of service: NAME, gpio: TOPIC, digital_output: TOPIC",
                component=name,
                field=where,
            )
        kind = kinds[0]
        numbers = {
            key: self.integer(entry[key], component=name, field=f"{where}.{key}")
            for key in ("index", "size")
            if key in entry
        }
        try:
            return Ros2Tool(
                kind,
                ros_name(entry[kind], f"{where}.{kind}"),
                numbers.get("index", 0),
                numbers.get("size", 1),
            )
        except ValueError as exc:
            self.fail(str(exc), component=name, field=where)

    def parse_components(self, value: object) -> tuple[Component, ...]:
        if not _is_list(value):
            self.fail(f"expected a list of components, got {_describe(value)}", field="components")
        if not value:
            self.fail("a site needs at least one component", field="components")
        components: list[Component] = []
        for index, entry in enumerate(value):
            if isinstance(entry, Mapping) and entry.get("family") == OBSTACLE_FAMILY:
                self.obstacles.append(self.parse_obstacle(entry, index))
            else:
                components.append(self.parse_component(entry, index))
        if not components:
            self.fail("a site needs at least one job component", field="components")
        return tuple(components)

    def parse_obstacle(self, value: Mapping[str, object], index: int) -> Obstacle:
        raw_name = value.get("name")
        who = raw_name if isinstance(raw_name, str) and raw_name.strip() else None
        prefix = "" if who else f"components[{index}]"
        entry = self.mapping(value, _OBSTACLE_KEYS, ("name", "shape"), component=who, field=prefix)
        name = self.text(entry["name"], component=who, field=_join(prefix, "name"))
        shape = self.mapping(
            entry["shape"],
            _SHAPE_KEYS,
            component=name,
            field=_join(prefix, "shape"),
            what="a shape mapping {box: [x, y, z]}, {cylinder: [r, h]} or {mesh: FILE}",
        )
        kinds = [k for k in ("box", "cylinder", "mesh") if k in shape]
        if len(kinds) != 1:
            self.fail(
                "give exactly one of box, cylinder, mesh",
                component=name,
                field=_join(prefix, "shape"),
                valid=("box", "cylinder", "mesh"),
            )
        kind_of_shape = kinds[0]
        where = _join(prefix, f"shape.{kind_of_shape}")
        mesh: str | None = None
        if kind_of_shape == "mesh":
            mesh = self.text(shape["mesh"], component=name, field=where)
            scale = 1.0
            if shape.get("scale") is not None:
                scale = self.positive(shape["scale"], component=name, field=_join(where, "scale"))
            size: tuple[float, ...] = (scale,)
        else:
            if "scale" in shape:
                self.fail(
                    "scale goes with mesh only", component=name, field=_join(prefix, "shape.scale")
                )
            raw = shape[kind_of_shape]
            wanted = 3 if kind_of_shape == "box" else 2
            if not _is_list(raw) or len(raw) != wanted:
                what = "[x, y, z] (full sizes)" if wanted == 3 else "[radius, height]"
                self.fail(f"expected {what}, got {_describe(raw)}", component=name, field=where)
            size = tuple(
                self.length(v, component=name, field=f"{where}[{i}]") for i, v in enumerate(raw)
            )
        pose = Pose()
        if entry.get("pose") is not None:
            poses = self.poses(entry["pose"], component=name, field=_join(prefix, "pose"))
            if len(poses) != 1:
                self.fail(
                    "an obstacle has one pose (its centre)",
                    component=name,
                    field=_join(prefix, "pose"),
                )
            pose = poses[0]
        kind = "obstacle"
        if entry.get("kind") is not None:
            kind = self.choice(
                entry["kind"],
                OBSTACLE_KINDS,
                "obstacle kind",
                component=name,
                field=_join(prefix, "kind"),
            )
        attrs: dict[str, str] = {}
        raw_attributes = entry.get("attributes")
        if raw_attributes is not None:
            if not isinstance(raw_attributes, Mapping) or not all(
                isinstance(k, str) and isinstance(v, str) for k, v in raw_attributes.items()
            ):
                self.fail(
                    f"expected a mapping of text to text, got {_describe(raw_attributes)}",
                    component=name,
                    field=_join(prefix, "attributes"),
                )
            attrs = dict(raw_attributes)
        return Obstacle(
            name=name,
            shape=kind_of_shape,  # type: ignore[arg-type]
            size=size,
            pose=pose,
            kind=kind,
            mesh=mesh,
            type=self.optional_text(entry.get("type"), component=name, field=_join(prefix, "type")),
            attributes=MappingProxyType(attrs),
        )

    def parse_component(self, value: object, index: int) -> Component:
        raw_name = value.get("name") if isinstance(value, Mapping) else None
        if isinstance(raw_name, str) and raw_name.strip():
            who: str | None = raw_name
            prefix = ""
        else:
            who, prefix = None, f"components[{index}]"
        entry = self.mapping(
            value,
            _COMPONENT_KEYS,
            ("name", "family", "pose"),
            component=who,
            field=prefix,
        )
        name = self.text(entry["name"], component=who, field=_join(prefix, "name"))

        def field(key: str) -> str:
            return _join(prefix, key)

        family = self.choice(
            entry["family"], FAMILIES, "family", component=name, field=field("family")
        )
        layer: str | None = None
        if entry.get("layer") is not None:
            layer = self.choice(
                entry["layer"], LAYERS, "layer", component=name, field=field("layer")
            )
        component_type = self.optional_text(entry.get("type"), component=name, field=field("type"))
        order: int | None = None
        if entry.get("order") is not None:
            order = self.integer(entry["order"], component=name, field=field("order"))
        parent = self.optional_text(entry.get("parent"), component=name, field=field("parent"))
        method = self.optional_text(entry.get("method"), component=name, field=field("method"))
        lists = {
            key: self.names(entry.get(key), component=name, field=field(key))
            for key in _OPERATION_FIELDS
        }
        attributes: dict[str, str] = {}
        raw_attributes = entry.get("attributes")
        if raw_attributes is not None:
            if not isinstance(raw_attributes, Mapping):
                self.fail(
                    f"expected a mapping of text to text, got {_describe(raw_attributes)}",
                    component=name,
                    field=field("attributes"),
                )
            for key, item in raw_attributes.items():
                if not isinstance(key, str) or not isinstance(item, str):
                    self.fail(
                        f"entry {key!r}: expected text: text, got {_describe(item)}",
                        component=name,
                        field=field("attributes"),
                    )
                attributes[key] = item

        if family == "workpiece":
            if layer is None:
                self.fail(
                    "a workpiece needs a layer", component=name, field=field("layer"), valid=LAYERS
                )
            if component_type is None:
                self.fail(
                    "a workpiece needs a type (materials are matched to targets by type)",
                    component=name,
                    field=field("type"),
                )
            if method is not None:
                self.fail(
                    "only connection and processing components have a method "
                    "(a workpiece lists its methods in connection, processing_m, processing_t)",
                    component=name,
                    field=field("method"),
                )
        else:
            if layer is not None:
                self.fail(
                    f"only workpieces have a layer; a {family} component has none",
                    component=name,
                    field=field("layer"),
                )
            if parent is None:
                self.fail(
                    f"a {family} component needs a parent (the target workpiece it belongs to)",
                    component=name,
                    field=field("parent"),
                )
            if method is None:
                self.fail(
                    f"a {family} component needs a method (e.g. "
                    + ("nailing" if family == "connection" else "cutting")
                    + ")",
                    component=name,
                    field=field("method"),
                )
            for key, methods in lists.items():
                if methods:
                    self.fail(
                        f"only workpieces list operations; a {family} component names its "
                        "method in 'method'",
                        component=name,
                        field=field(key),
                    )
        poses = self.poses(entry["pose"], component=name, field=field("pose"))
        try:
            return Component(
                name=name,
                family=family,  # type: ignore[arg-type]
                poses=poses,
                layer=layer,  # type: ignore[arg-type]
                type=component_type,
                order=order,
                parent=parent,
                method=method,
                connection=lists["connection"],
                processing_m=lists["processing_m"],
                processing_t=lists["processing_t"],
                attributes=MappingProxyType(attributes),
            )
        except (TypeError, ValueError) as exc:
            self.fail(_strip_prefix(str(exc), f"component {name}: "), component=name)

    def parse_simulation(self, value: object) -> Simulation:
        if value is None:
            return Simulation()
        sim = self.mapping(value, _SIMULATION_KEYS, component=None, field="simulation")
        faults: list[Fault] = []
        raw_faults = sim.get("faults")
        if raw_faults is not None:
            if not _is_list(raw_faults):
                self.fail(
                    f"expected a list of faults, got {_describe(raw_faults)}",
                    field="simulation.faults",
                )
            for index, raw in enumerate(raw_faults):
                faults.append(self.parse_fault(raw, f"simulation.faults[{index}]"))
        noise = Noise()
        if sim.get("noise") is not None:
            raw_noise = self.mapping(
                sim["noise"], _NOISE_KEYS, component=None, field="simulation.noise"
            )
            position = orientation = 0.0
            if "position" in raw_noise:
                position = self.non_negative(
                    raw_noise["position"], component=None, field="simulation.noise.position"
                )
            if "orientation" in raw_noise:
                orientation = self.non_negative(
                    raw_noise["orientation"], component=None, field="simulation.noise.orientation"
                )
            try:
                noise = Noise(
                    position * self.units.length_scale, orientation * self.units.angle_scale
                )
            except ValueError as exc:
                self.fail(str(exc), field="simulation.noise")
        seed = 0
        if sim.get("seed") is not None:
            seed = self.integer(sim["seed"], component=None, field="simulation.seed")
        return Simulation(faults=tuple(faults), noise=noise, seed=seed)

    def parse_fault(self, value: object, where: str) -> Fault:
        raw = self.mapping(value, _FAULT_KEYS, ("primitive",), component=None, field=where)
        primitive = self.text(raw["primitive"], component=None, field=f"{where}.primitive")
        workpiece = self.optional_text(
            raw.get("workpiece"), component=None, field=f"{where}.workpiece"
        )
        times = 1
        if raw.get("times") is not None:
            times = self.integer(raw["times"], component=None, field=f"{where}.times")
            if times < 1:
                self.fail(f"must be >= 1, got {times}", field=f"{where}.times")
        kind: str | None = None
        if raw.get("kind") is not None:
            kind = self.choice(
                raw["kind"], _FAULT_KINDS, "fault kind", component=None, field=f"{where}.kind"
            )
        offset = _DEFAULT_FAULT_OFFSET
        if raw.get("offset") is not None:
            offset = self.number(raw["offset"], component=None, field=f"{where}.offset")
            offset *= self.units.length_scale
        try:
            return Fault(
                primitive=primitive, workpiece=workpiece, times=times, kind=kind, offset=offset
            )
        except (TypeError, ValueError) as exc:
            self.fail(str(exc), field=where)


def _strip_prefix(text: str, prefix: str) -> str:
    return text[len(prefix) :] if text.startswith(prefix) else text
