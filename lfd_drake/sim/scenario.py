"""Scenario files: one dataclass of Drake's own config structs, loaded from YAML.

A scenario describes a whole station: the plant, the models (Drake model directives),
the objects and how their pose is randomised on the table, the camera, the depth noise,
the controller, visualisation and the simulator. Files live in ``diagrams/`` and are
loaded with :func:`LoadScenario`, which layers a file and then inline YAML text over the
defaults, as ``manipulation.station.LoadScenario`` does::

    scenario = LoadScenario(
        filename="diagrams/box1.scenario.yaml",
        data="random_seed: 7\\ncameras: {}",
    )

Unknown fields, bad values and YAML syntax errors fail with a :class:`ScenarioError`
that names the file (or ``<data>``) and the field (or the line and column).
"""

import dataclasses as dc
from pathlib import Path

import numpy as np
import yaml
from pydrake.common.yaml import yaml_dump, yaml_dump_typed, yaml_load, yaml_load_typed
from pydrake.multibody.parsing import ModelDirective
from pydrake.multibody.plant import MultibodyPlantConfig
from pydrake.systems.analysis import SimulatorConfig
from pydrake.systems.sensors import CameraConfig
from pydrake.visualization import VisualizationConfig

from lfd_drake.fileio import yaml_error_message
from lfd_drake.sim.camera_crop import CropCamera
from lfd_drake.sim.panda import HOME_Q, VISUAL_MAX_FACES


class ScenarioError(ValueError):
    """A scenario file or value is invalid; the message names the file and field."""


@dc.dataclass
class ObjectConfig:
    """An articulated object of interest on the table.

    The pose of ``base_body`` is drawn uniformly from the ranges at every
    :func:`lfd_drake.sim.station.RandomizeObjects` call (x, y in metres in the world
    frame, yaw in degrees about world z).
    """

    name: str = ""
    #: "hinged_lid" (revolute ``outcome_joint``, radians), "drawer" (prismatic, m)
    #: or "container" (its outcome is the fraction of the ``contents`` pieces
    #: inside it; ``outcome_joint`` empty, or a joint held at ``initial_opening``,
    #: e.g. oct1's lid open for pouring into it).
    kind: str = "hinged_lid"
    base_body: str = "base"
    outcome_joint: str = "lid_hinge"
    initial_opening: float = 0.0
    x_range: list[float] = dc.field(default_factory=lambda: [0.5, 0.5])
    y_range: list[float] = dc.field(default_factory=lambda: [0.0, 0.0])
    yaw_range_deg: list[float] = dc.field(default_factory=lambda: [0.0, 0.0])
    #: A container's contents: the model instance of the pieces counted, and the
    #: region of the object frame O that counts as inside: within
    #: ``interior_radius`` of O's z axis and below ``interior_height`` [m].
    contents: str = ""
    interior_radius: float = 0.0
    interior_height: float = 0.0

    @property
    def opening_signal(self) -> str:
        """The signal of the station's ground-truth outcome port
        ``{name}.{signal}``: ``lid_angle`` [rad] for a hinged lid, ``opening``
        [m] for a drawer, ``fill_fraction`` (0-1) for a container."""
        return {"hinged_lid": "lid_angle", "drawer": "opening"}.get(
            self.kind, "fill_fraction"
        )


@dc.dataclass
class PiecesConfig:
    """Small free bodies that start in a cup held by the robot (the Pour skill's
    pasta in the ladle, ``models/ladle.dmd.yaml``): every body of
    ``model_instance`` is put on a grid above the cup's floor at each robot reset
    (:func:`lfd_drake.sim.pour.PlacePieces`). Empty ``model_instance``: none."""

    model_instance: str = ""
    #: The cup: a body of the scenario (``instance::body``), the centre of its
    #: inner floor in the body's frame, its inner size across (x, y) and the
    #: height of its walls above the floor [m].
    cup_body: str = "ladle::ladle"
    p_BF: list[float] = dc.field(default_factory=lambda: [0.15, 0.0, -0.04])
    inner_size: list[float] = dc.field(default_factory=lambda: [0.10, 0.10])
    wall_height: float = 0.05
    #: Piece radius and grid pitch [m] (pitch > 2 radius: no overlap at start).
    radius: float = 0.01
    pitch: float = 0.0215


@dc.dataclass
class RobotConfig:
    """The Panda model instance and its end-effector frame E."""

    model_instance: str = "panda"
    #: Body that E is fixed to, and E's offset along that body's z axis [m].
    #: E sits at the tool centre point between the finger pads, z along the fingers.
    hand_body: str = "panda_hand"
    tcp_offset: float = 0.1034
    home_q: list[float] = dc.field(default_factory=lambda: list(HOME_Q))
    #: Finger opening width [m] at start (0 = closed).
    initial_gripper_width: float = 0.0
    #: Triangles per visual mesh of the converted Panda, which the camera renders
    #: every frame (software rendering here: fewer is faster; 1000 moves the
    #: PCAE features by what another depth-noise draw does, docs/performance.md).
    visual_max_faces: int = VISUAL_MAX_FACES
    #: Triangles per mesh of the Panda the cameras render (copies of the visual
    #: meshes with the perception role; Meshcat keeps ``visual_max_faces``).
    #: ``None``: the cameras see the visual meshes. 1000 against 4000 moves the
    #: PCAE features less than another depth-noise draw (docs/performance.md).
    camera_max_faces: int | None = None


@dc.dataclass
class ControllerConfig:
    """Joint-space inverse-dynamics control behind a differential-IK Cartesian input."""

    kp_arm: float = 400.0
    kp_fingers: float = 100.0
    #: Differential IK integration step [s] and joint speed limit [rad/s].
    diff_ik_time_step: float = 0.01
    joint_speed_limit: float = 1.5
    #: Gain pulling the arm's null space toward ``home_q`` [1/s].
    joint_centering_gain: float = 1.0


@dc.dataclass
class DepthNoiseConfig:
    """A Kinect-V1-like depth error model applied to the rendered depth image.

    Per pixel: Gaussian noise with standard deviation
    ``sigma_base + sigma_quadratic * (z - 0.4)**2`` (after Nguyen et al. 2012), and
    with probability ``dropout`` no reading (NaN). Depths outside
    ``[min_range, max_range]`` read as no return (NaN too close, +inf too far).
    """

    enabled: bool = True
    sigma_base: float = 0.0012
    sigma_quadratic: float = 0.0019
    dropout: float = 0.01
    min_range: float = 0.5
    max_range: float = 4.0


@dc.dataclass
class PerceptionRegion:
    """A world box [m] that holds everything perception needs to see: the
    objects over their pose ranges with their parts' whole motion, and a margin.

    With ``crop``, :func:`LoadScenario` crops every camera to the pixels where
    the box appears (:func:`lfd_drake.sim.camera_crop.CropCamera`): the same
    sensor, but only that window is rendered, noised and segmented. Its pixels
    are the full image's, so perception sees what it saw in the full image as
    long as the box holds the object. Empty ``lower`` / ``upper``: no region.
    """

    lower: list[float] = dc.field(default_factory=list)
    upper: list[float] = dc.field(default_factory=list)
    crop: bool = False


#: The YAML layer that crops a scenario's cameras to its perception region.
CROP_CAMERAS = "perception_region: {crop: true}"


def _default_plant_config() -> MultibodyPlantConfig:
    return MultibodyPlantConfig(
        time_step=0.004,
        contact_model="point",
        discrete_contact_approximation="sap",
    )


@dc.dataclass
class Scenario:
    """Everything :func:`lfd_drake.sim.station.MakeStation` needs to build a station.

    ``base``: another scenario file (relative to this one) whose values this file
    starts from and overrides field by field, e.g. a camera at another resolution
    over ``box1.scenario.yaml``. Resolved by :func:`LoadScenario`; empty after.
    """

    base: str = ""
    random_seed: int = 0
    plant_config: MultibodyPlantConfig = dc.field(default_factory=_default_plant_config)
    directives: list[ModelDirective] = dc.field(default_factory=list)
    robot: RobotConfig = dc.field(default_factory=RobotConfig)
    objects: list[ObjectConfig] = dc.field(default_factory=list)
    pieces: PiecesConfig = dc.field(default_factory=PiecesConfig)
    cameras: dict[str, CameraConfig] = dc.field(default_factory=dict)
    depth_noise: DepthNoiseConfig = dc.field(default_factory=DepthNoiseConfig)
    perception_region: PerceptionRegion = dc.field(default_factory=PerceptionRegion)
    controller: ControllerConfig = dc.field(default_factory=ControllerConfig)
    visualization: VisualizationConfig = dc.field(
        default_factory=lambda: VisualizationConfig(
            publish_contacts=False, publish_proximity=False, publish_inertia=False
        )
    )
    simulator_config: SimulatorConfig = dc.field(
        default_factory=lambda: SimulatorConfig(
            integration_scheme="runge_kutta3", publish_every_time_step=False
        )
    )


def _check_range(where: str, field: str, values: list[float]) -> None:
    if len(values) != 2 or not np.all(np.isfinite(values)) or values[0] > values[1]:
        raise ScenarioError(
            f"{where}: {field} must be [low, high] with low <= high, got {values}"
        )


def _check_region(where: str, region: PerceptionRegion) -> None:
    lo, hi = region.lower, region.upper
    if not lo and not hi:
        if region.crop:
            raise ScenarioError(
                f"{where}: perception_region.crop needs perception_region.lower "
                "and .upper"
            )
        return
    if len(lo) != 3 or len(hi) != 3 or not np.all(np.isfinite([*lo, *hi])):
        raise ScenarioError(
            f"{where}: perception_region.lower and .upper must be 3 finite "
            f"numbers each, got {lo} and {hi}"
        )
    if not np.all(np.less(lo, hi)):
        raise ScenarioError(
            f"{where}: perception_region.lower {lo} must be below .upper {hi} "
            "in x, y and z"
        )


def CropCameras(scenario: Scenario, where: str = "<scenario>") -> Scenario:
    """``scenario`` with every camera cropped to its ``perception_region`` when
    the region's ``crop`` is set (unchanged otherwise; idempotent)."""
    region = scenario.perception_region
    if not region.crop:
        return scenario
    try:
        cameras = {
            name: CropCamera(cam, region.lower, region.upper, name)
            for name, cam in scenario.cameras.items()
        }
    except ValueError as e:
        raise ScenarioError(f"{where}: {e}") from None
    return dc.replace(scenario, cameras=cameras)


def ValidateScenario(scenario: Scenario, where: str = "<scenario>") -> Scenario:
    """Checks values that the YAML types cannot; raises :class:`ScenarioError`."""
    if scenario.plant_config.time_step <= 0:
        raise ScenarioError(
            f"{where}: plant_config.time_step must be > 0 (a discrete plant), "
            f"got {scenario.plant_config.time_step}"
        )
    if len(scenario.robot.home_q) != 7:
        raise ScenarioError(
            f"{where}: robot.home_q must have 7 entries, "
            f"got {len(scenario.robot.home_q)}"
        )
    for field in ("visual_max_faces", "camera_max_faces"):
        faces = getattr(scenario.robot, field)
        if faces is not None and faces < 100:
            raise ScenarioError(
                f"{where}: robot.{field} must be at least 100 triangles a mesh, "
                f"got {faces}"
            )
    names = set()
    for i, obj in enumerate(scenario.objects):
        field = f"objects[{i}]"
        if not obj.name:
            raise ScenarioError(f"{where}: {field}.name is empty")
        if obj.name in names:
            raise ScenarioError(f"{where}: {field}.name '{obj.name}' is repeated")
        names.add(obj.name)
        if obj.kind not in ("hinged_lid", "drawer", "container"):
            raise ScenarioError(
                f"{where}: {field}.kind must be 'hinged_lid', 'drawer' or "
                f"'container', got '{obj.kind}'"
            )
        if obj.kind == "container" and not (
            obj.contents and obj.interior_radius > 0 and obj.interior_height > 0
        ):
            raise ScenarioError(
                f"{where}: {field}: a container needs contents (a model instance) "
                "and interior_radius, interior_height > 0"
            )
        if obj.kind != "container" and not obj.outcome_joint:
            raise ScenarioError(f"{where}: {field}.outcome_joint is empty")
        _check_range(where, f"{field}.x_range", obj.x_range)
        _check_range(where, f"{field}.y_range", obj.y_range)
        _check_range(where, f"{field}.yaw_range_deg", obj.yaw_range_deg)
    for name, cam in scenario.cameras.items():
        field = f"cameras.{name}"
        if cam.width <= 0 or cam.height <= 0:
            raise ScenarioError(f"{where}: {field}: width and height must be > 0")
        if cam.fps <= 0:
            raise ScenarioError(f"{where}: {field}.fps must be > 0, got {cam.fps}")
        if cam.name != name:
            raise ScenarioError(
                f"{where}: {field}.name must equal its key '{name}', got '{cam.name}'"
            )
    _check_region(where, scenario.perception_region)
    noise = scenario.depth_noise
    if not 0.0 <= noise.dropout < 1.0:
        raise ScenarioError(
            f"{where}: depth_noise.dropout must be in [0, 1), got {noise.dropout}"
        )
    if noise.sigma_base < 0 or noise.sigma_quadratic < 0:
        raise ScenarioError(f"{where}: depth_noise sigmas must be >= 0")
    if not 0 <= noise.min_range < noise.max_range:
        raise ScenarioError(f"{where}: depth_noise needs 0 <= min_range < max_range")
    pieces = scenario.pieces
    if pieces.model_instance:
        if len(pieces.p_BF) != 3 or len(pieces.inner_size) != 2:
            raise ScenarioError(
                f"{where}: pieces.p_BF needs 3 entries and pieces.inner_size 2"
            )
        if not 0 < 2 * pieces.radius < pieces.pitch:
            raise ScenarioError(
                f"{where}: pieces.pitch ({pieces.pitch:g}) must exceed twice "
                f"pieces.radius ({pieces.radius:g}) so the pieces start apart"
            )
        if "::" not in pieces.cup_body:
            raise ScenarioError(
                f"{where}: pieces.cup_body must be 'instance::body', "
                f"got '{pieces.cup_body}'"
            )
    ctl = scenario.controller
    for field in ("kp_arm", "kp_fingers", "diff_ik_time_step", "joint_speed_limit"):
        if getattr(ctl, field) <= 0:
            raise ScenarioError(f"{where}: controller.{field} must be > 0")
    return scenario


#: What Drake's typed YAML loader raises for a value of the wrong type or an
#: unknown field.
_LOAD_ERRORS = (RuntimeError, ValueError, TypeError, AssertionError)


def _fails(tree: dict) -> bool:
    try:
        yaml_load_typed(schema=Scenario, data=yaml_dump(tree), defaults=Scenario())
    except _LOAD_ERRORS:
        return True
    return False


def _culprit(doc: object) -> str:
    """The dotted path (``objects[0].initial_opening``) of the first field of the
    YAML document ``doc`` that the typed loader rejects on its own; ``""`` if
    none does alone."""
    path: list[str | int] = []

    def tree(leaf: object) -> dict:
        for key in reversed(path):
            leaf = [leaf] if isinstance(key, int) else {key: leaf}
        assert isinstance(leaf, dict)
        return leaf

    value = doc
    while isinstance(value, dict | list):
        items = value.items() if isinstance(value, dict) else enumerate(value)
        for key, item in items:
            path.append(key)
            if _fails(tree(item)):
                value = item
                break
            path.pop()
        else:
            break
    text = ""
    for key in path:
        text += f"[{key}]" if isinstance(key, int) else (f".{key}" if text else key)
    return text


def _plain_tree(data: str) -> object:
    """``data`` as plain YAML (``None`` for an empty document); ``{}`` where it
    uses Drake's typed tags, such as ``!FovDegrees`` in a dumped scenario, which
    only the typed loader reads. A syntax error raises ``yaml.YAMLError``."""
    try:
        return yaml_load(data=data)
    except yaml.constructor.ConstructorError:
        return {}


def _load_error(where: str, exc: Exception, doc: object) -> ScenarioError:
    """A :class:`ScenarioError` for what the typed loader raised on ``doc``,
    naming the field."""
    try:
        field = _culprit(doc) if isinstance(doc, dict) else ""
    except Exception:  # noqa: BLE001 - only the message gets less precise
        field = ""
    return ScenarioError(f"{where}: {field}: {exc}" if field else f"{where}: {exc}")


def LoadScenario(
    *,
    filename: str | Path | None = None,
    data: str | None = None,
    defaults: Scenario | None = None,
) -> Scenario:
    """Loads a :class:`Scenario`: the defaults, then ``filename``, then ``data``.

    Each layer overrides the fields it names; then, if the
    ``perception_region`` says ``crop``, the cameras are cropped to it
    (:func:`CropCameras`). Raises :class:`ScenarioError` naming the file (or
    ``<data>``) and the offending field.
    """
    scenario = defaults if defaults is not None else Scenario()
    where = "<defaults>"
    if filename is not None:
        path = Path(filename)
        where = str(path)
        scenario = _load_file(path, scenario, ())
    if data is not None:
        where = f"{where} + <data>" if filename is not None else "<data>"
        try:
            doc = _plain_tree(data) if data.strip() else None
        except yaml.YAMLError as e:
            raise ScenarioError(yaml_error_message("<data>", e)) from None
        try:
            if doc is not None:  # else an empty document: nothing to layer
                scenario = yaml_load_typed(
                    schema=Scenario, data=data, defaults=scenario
                )
        except yaml.YAMLError as e:  # a tag the typed loader cannot construct
            raise ScenarioError(yaml_error_message("<data>", e)) from None
        except _LOAD_ERRORS as e:
            raise _load_error("<data>", e, doc) from e
        if scenario.base:
            raise ScenarioError("<data>: base: only a scenario file can name a base")
    return CropCameras(ValidateScenario(scenario, where), where)


def _load_file(path: Path, defaults: Scenario, seen: tuple[Path, ...]) -> Scenario:
    """``path`` over ``defaults``, after its ``base`` chain (resolved, then
    cleared)."""
    if not path.exists():
        raise ScenarioError(f"{path}: scenario file not found")
    if path.is_dir():
        raise ScenarioError(f"{path}: is a directory, not a scenario file")
    if path.resolve() in seen:
        chain = " -> ".join(str(p) for p in (*seen, path.resolve()))
        raise ScenarioError(f"{path}: base: the scenario files form a cycle ({chain})")
    try:
        doc = yaml_load(filename=str(path))
    except yaml.YAMLError as e:
        raise ScenarioError(yaml_error_message(str(path), e)) from None
    except (OSError, UnicodeDecodeError) as e:
        why = getattr(e, "strerror", None) or e
        raise ScenarioError(f"{path}: cannot read: {why}") from None
    try:
        base = doc.get("base", "") if isinstance(doc, dict) else ""
        if base:
            if not (path.parent / base).exists():
                raise ScenarioError(
                    f"{path}: base: {path.parent / base}: scenario file not found"
                )
            defaults = _load_file(path.parent / base, defaults, (*seen, path.resolve()))
        scenario = yaml_load_typed(
            schema=Scenario, filename=str(path), defaults=defaults
        )
    except ScenarioError:
        raise
    except _LOAD_ERRORS as e:
        raise _load_error(str(path), e, doc) from e
    scenario.base = ""
    return scenario


def DumpScenario(scenario: Scenario) -> str:
    """The scenario as YAML text that :func:`LoadScenario` reads back."""
    return yaml_dump_typed(scenario)
