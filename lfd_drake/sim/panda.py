"""The Franka Panda model, built offline from the PyPI package ``example-robot-data``.

Drake's own Panda (``package://drake_models/franka_description/...``) is downloaded on
first use, which fails on machines without network. This module converts the Panda
description shipped by ``example-robot-data`` (Apache-2.0) into a Drake-ready model,
once, into a cache directory:

- STL collision meshes and DAE visual meshes are re-exported as OBJ with normals
  (Drake 1.51 rejects ``.stl`` collision geometry and ignores ``.dae`` visuals);
- every joint gets a ``<transmission>`` (the source has none), and the finger joints
  stop mimicking each other, so that ``InverseDynamicsController`` finds all nine
  joints actuated;
- the SRDF's disabled collision pairs become Drake collision filter groups (without
  them the home pose starts in collision);
- a ``package.xml`` names the directory ``lfd_drake_panda`` so scenario directives can
  refer to ``package://lfd_drake_panda/panda_arm_hand.urdf``.

The conversion is written to a temporary directory and renamed into place, so an
interrupted run never leaves a half-written model behind.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import site
import sys
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

#: The package name the converted model is registered under.
PANDA_PACKAGE = "lfd_drake_panda"
#: The model file inside that package.
PANDA_URDF = "panda_arm_hand.urdf"
#: Bump when the conversion below changes; it is part of the cache key.
_CONVERSION_VERSION = "4"
#: Visual meshes are decimated to at most this many triangles each: the camera
#: renders them every frame and Meshcat replays embed them.
VISUAL_MAX_FACES = 4000

#: Arm joints, in order, and the two finger joints.
ARM_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
FINGER_JOINTS = ("panda_finger_joint1", "panda_finger_joint2")
#: The home configuration of the arm [rad] (Franka's published "ready" pose;
#: ``panda_link8`` is then at about ``[0.307, 0, 0.590]`` in the base frame).
HOME_Q = np.array([0.0, -np.pi / 4, 0.0, -3 * np.pi / 4, 0.0, np.pi / 2, np.pi / 4])
#: Distance from ``panda_hand`` to the tool centre point between the finger pads [m].
HAND_TO_TCP = 0.1034

# Colours per link for the converted (single-material) visual meshes.
_WHITE = "0.92 0.92 0.92 1"
_DARK = "0.25 0.25 0.27 1"
_LINK_COLORS = {
    "panda_link0": _WHITE,
    "panda_link1": _WHITE,
    "panda_link2": _WHITE,
    "panda_link3": _WHITE,
    "panda_link4": _WHITE,
    "panda_link5": _WHITE,
    "panda_link6": _WHITE,
    "panda_link7": _DARK,
    "panda_hand": _WHITE,
    "panda_leftfinger": _DARK,
    "panda_rightfinger": _DARK,
}


def example_robot_data_panda_dir() -> Path:
    """The ``panda_description`` directory of the installed ``example-robot-data``."""
    candidates = [Path(p) for p in site.getsitepackages()]
    candidates.append(Path(site.getusersitepackages()))
    candidates += [Path(p) for p in sys.path if p]
    for base in candidates:
        d = base / "cmeel.prefix/share/example-robot-data/robots/panda_description"
        if (d / "urdf/panda.urdf").exists():
            return d
    raise FileNotFoundError(
        "example-robot-data's panda_description was not found in site-packages; "
        "install it with `pip install example-robot-data`."
    )


def default_cache_dir() -> Path:
    """``$LFD_DRAKE_CACHE`` or ``~/.cache/lfd_drake``."""
    env = os.environ.get("LFD_DRAKE_CACHE")
    if env:
        return Path(env)
    return Path(os.path.expanduser("~/.cache/lfd_drake"))


def _source_key(src: Path) -> str:
    h = hashlib.sha256(_CONVERSION_VERSION.encode())
    for f in sorted((src / "urdf").glob("*.urdf")) + sorted(src.glob("srdf/*.srdf")):
        h.update(f.read_bytes())
    return h.hexdigest()[:12]


def _export_obj(mesh_file: Path, out_file: Path, max_faces: int | None = None) -> None:
    import trimesh

    loaded = trimesh.load(str(mesh_file), force="mesh", process=True)
    # Drop texture/material info: Drake colours the mesh from the URDF material.
    mesh = trimesh.Trimesh(vertices=loaded.vertices, faces=loaded.faces, process=True)
    if max_faces is not None and len(mesh.faces) > max_faces:
        mesh = mesh.simplify_quadric_decimation(face_count=max_faces)
    mesh.fix_normals()
    text = trimesh.exchange.obj.export_obj(
        mesh, include_normals=True, include_color=False, include_texture=False
    )
    out_file.write_text(text)


def _disabled_pairs(srdf: Path) -> list[tuple[str, str]]:
    root = ET.parse(srdf).getroot()
    return [
        (e.get("link1"), e.get("link2"))
        for e in root.iter("disable_collisions")
        if e.get("link1") and e.get("link2")
    ]


def _convert(src: Path, dst: Path, max_faces: int = VISUAL_MAX_FACES) -> None:
    (dst / "meshes").mkdir(parents=True)
    tree = ET.parse(src / "urdf/panda.urdf")
    robot = tree.getroot()
    robot.set("xmlns:drake", "http://drake.mit.edu")

    converted: dict[str, str] = {}
    for link in robot.iter("link"):
        name = link.get("name")
        for role in ("visual", "collision"):
            for elem in link.findall(role):
                mesh = elem.find("geometry/mesh")
                if mesh is None:
                    continue
                rel = mesh.get("filename").split("panda_description/", 1)[1]
                stem = Path(rel).stem
                out_name = f"meshes/{stem}_{role}.obj"
                if out_name not in converted:
                    limit = max_faces if role == "visual" else None
                    _export_obj(src / rel, dst / out_name, limit)
                    converted[out_name] = rel
                mesh.set("filename", out_name)
            if role == "visual":
                for elem in link.findall("visual"):
                    if elem.find("material") is None:
                        mat = ET.SubElement(elem, "material", name=f"{name}_color")
                        ET.SubElement(mat, "color", rgba=_LINK_COLORS.get(name, _WHITE))

    for joint in robot.iter("joint"):
        # Drake ignores the ROS safety controller; its warnings would be noise.
        for tag in ("mimic", "safety_controller"):
            for child in joint.findall(tag):
                joint.remove(child)

    for jname in ARM_JOINTS + FINGER_JOINTS:
        tr = ET.SubElement(robot, "transmission", name=f"{jname}_tran")
        ET.SubElement(tr, "type").text = "transmission_interface/SimpleTransmission"
        j = ET.SubElement(tr, "joint", name=jname)
        ET.SubElement(j, "hardwareInterface").text = "EffortJointInterface"
        a = ET.SubElement(tr, "actuator", name=f"{jname}_motor")
        ET.SubElement(a, "mechanicalReduction").text = "1"

    # SRDF disabled pairs -> one filter group per link, ignoring its partners.
    pairs = _disabled_pairs(src / "srdf/panda.srdf")
    partners: dict[str, set[str]] = {}
    for a, b in pairs:
        partners.setdefault(a, set()).add(b)
        partners.setdefault(b, set())
    for link_name in sorted(partners):
        g = ET.SubElement(
            robot, "drake:collision_filter_group", name=f"srdf_{link_name}"
        )
        ET.SubElement(g, "drake:member", link=link_name)
        for other in sorted(partners[link_name]):
            ET.SubElement(
                g, "drake:ignored_collision_filter_group", name=f"srdf_{other}"
            )

    ET.indent(tree)
    tree.write(dst / PANDA_URDF, xml_declaration=True, encoding="utf-8")
    (dst / "package.xml").write_text(
        '<?xml version="1.0"?>\n<package format="2">\n'
        f"  <name>{PANDA_PACKAGE}</name>\n  <version>0.0.0</version>\n"
        "  <description>Franka Panda converted from example-robot-data for Drake"
        " by lfd_drake.</description>\n"
        '  <maintainer email="noreply@example.com">lfd_drake</maintainer>\n'
        "  <license>Apache-2.0</license>\n</package>\n"
    )
    shutil.copy(src / "LICENSE", dst / "LICENSE")


def ensure_panda_model(
    cache_dir: Path | None = None, max_faces: int = VISUAL_MAX_FACES
) -> Path:
    """Converts the Panda once and returns the package directory holding it.

    The directory holds ``package.xml`` (package ``lfd_drake_panda``),
    ``panda_arm_hand.urdf`` and ``meshes/``; its visual meshes have at most
    ``max_faces`` triangles each (one cached copy per value). Later calls return
    at once.
    """
    max_faces = int(max_faces)
    if max_faces < 100:
        raise ValueError(f"max_faces: at least 100 triangles a mesh, got {max_faces}")
    src = example_robot_data_panda_dir()
    base = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    suffix = "" if max_faces == VISUAL_MAX_FACES else f"_faces{max_faces}"
    dst = base / f"panda_{_source_key(src)}{suffix}"
    if (dst / PANDA_URDF).exists():
        return dst
    base.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".panda_tmp_", dir=base))
    try:
        _convert(src, tmp / "pkg", max_faces)
        try:
            os.replace(tmp / "pkg", dst)
        except OSError:
            # Another process finished first; its copy is as good as ours.
            if not (dst / PANDA_URDF).exists():
                raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return dst
