"""The parsers of the tool and data commands: ``render``, ``replay``, ``bench``,
``pretrain-pcae``, ``record`` and ``dataset summary | build | plot | features``.

Cheap to import: the handlers (``"module:function"``, see
:func:`lfd_drake.cli.options.add_command`) are imported when their command runs.
"""

from __future__ import annotations

import argparse
from typing import Any

from lfd_drake.cli.options import EXECUTION_TITLE, add_command, add_options
from lfd_drake.experiments.settings import FEATURES, MODES, Execution
from lfd_drake.resources import ResourceError, scenario_file

__all__ = ["add_data_commands", "add_tool_commands"]

#: Help of the ``--scenario`` options.
SCENARIO_HELP = "packaged scenario name (box1, box1_fast, ...) or a scenario file"
#: Where the dataset commands' handlers are.
DATASET = "lfd_drake.cli.dataset_commands"


def scenario_path(name: str) -> str:
    """``--scenario``: a packaged scenario name or a file, as a file path."""
    try:
        return str(scenario_file(name))
    except ResourceError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def _add_render(sub: Any) -> None:
    p = add_command(
        sub,
        "render",
        "lfd_drake.tools.render:render_main",
        help="write the camera's RGB, depth and label images",
    )
    p.add_argument("--scenario", default="box1", type=scenario_path, help=SCENARIO_HELP)
    p.add_argument("--data", default=None, help="inline YAML layered over the file")
    p.add_argument("--out", required=True, help="PNG to write")
    p.add_argument("--camera", default="camera")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--opening", action="append", help="NAME=VALUE initial opening, repeatable"
    )
    p.add_argument(
        "--segmentation",
        action="store_true",
        help="overlay the segmented object and its bounding box",
    )


def _add_replay(sub: Any) -> None:
    p = add_command(
        sub,
        "replay",
        "lfd_drake.sim.replay:replay_main",
        help="replay a saved trajectory in Meshcat",
    )
    p.add_argument("file", nargs="?", help="trajectory .npz (omit with --list)")
    p.add_argument("--list", metavar="DIR", help="list trajectory files under DIR")
    p.add_argument("--html", metavar="OUT", help="write a self-contained HTML replay")
    p.add_argument("--overwrite", action="store_true")
    p.add_argument(
        "--wait",
        type=float,
        default=None,
        help="seconds to keep the live Meshcat up "
        "(default: until Enter, 0 with --html)",
    )


def _add_bench(sub: Any) -> None:
    p = add_command(
        sub,
        "bench",
        "lfd_drake.tools.bench:bench_main",
        help="benchmarks (JSON with --json)",
    )
    p.add_argument("what", choices=["station", "perception", "rollouts", "train"])
    p.add_argument("--scenario", default="box1", type=scenario_path, help=SCENARIO_HELP)
    p.add_argument("--seconds", type=float, default=5.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--views", type=int, default=16, help="perception: views each")
    p.add_argument(
        "--pcae", default=None, help="perception: PCAE weights file, or task | generic"
    )
    p.add_argument(
        "--objects",
        default="box1,box2",
        help="perception: objects (their diagrams/NAME.scenario.yaml), e.g. "
        "box1,box2,sqr1,oct1,drawer",
    )
    p.add_argument(
        "--cores",
        type=int,
        default=None,
        help="pin to this many cores (0: no pinning; default 1, rollouts: 0)",
    )
    g = p.add_argument_group("rollouts / train")
    g.add_argument("--workers", default="1,2", help="rollouts: worker counts, 1,2")
    g.add_argument("--backend", choices=["local", "ray"], default="local")
    g.add_argument("--address", default=None, help="ray: auto or HOST:PORT")
    g.add_argument("--rollouts", type=int, default=8, help="rollouts per count")
    g.add_argument("--method", default="ours", help="rollouts: goal model")
    g.add_argument("--data", default=None, help="dataset dir (default data/standard)")
    g.add_argument("--demos", type=int, default=None, help="3 rollouts, 20 train")
    g.add_argument("--epochs", type=int, default=None, help="20 rollouts, 400 train")
    g.add_argument(
        "--duration", type=float, default=None, help="rollouts: DMP duration [s]"
    )
    g.add_argument("--settle", type=float, default=1.5, help="rollouts: [s]")
    g.add_argument(
        "--profile",
        default=None,
        metavar="FILE",
        help="rollouts: also cProfile one rollout in this process, stats to FILE",
    )
    p.add_argument("--json", action="store_true")


def _add_pretrain(sub: Any) -> None:
    p = add_command(
        sub,
        "pretrain-pcae",
        "lfd_drake.tools.pretrain:pretrain_main",
        help="pretrain the point cloud autoencoder (skill-agnostic)",
    )
    p.add_argument("--out", default="out/pcae")
    p.add_argument(
        "--corpus",
        choices=("task", "generic"),
        default="task",
        help="task: box1/box2 views + primitives; generic: no task object, no lid "
        "(pybullet meshes, needs the pretrain extra)",
    )
    p.add_argument("--per-object", type=int, default=600, help="rendered clouds each")
    p.add_argument("--synthetic", type=int, default=800, help="primitive shapes")
    p.add_argument("--meshes", type=int, default=1000, help="generic: random_urdfs")
    p.add_argument("--views", type=int, default=2, help="generic: views per mesh")
    p.add_argument(
        "--primitives", type=int, default=200, help="generic: rendered primitives"
    )
    p.add_argument(
        "--probe-per-object",
        type=int,
        default=100,
        help="generic: held-out box1/box2 views for the lid-angle probe",
    )
    p.add_argument("--epochs", type=int, default=10)
    p.add_argument("--batch-size", type=int, default=50)
    p.add_argument("--lr", type=float, default=5e-4)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=2)


def add_tool_commands(sub: Any) -> None:
    """``render``, ``replay``, ``bench``, ``pretrain-pcae``."""
    _add_render(sub)
    _add_replay(sub)
    _add_bench(sub)
    _add_pretrain(sub)


def _add_record(sub: Any) -> None:
    p = add_command(
        sub,
        "record",
        f"{DATASET}:record_main",
        help="record simulated demonstrations (positives and near-misses)",
    )
    p.add_argument("--object", default="box1", help="comma-separated, e.g. box1,box2")
    p.add_argument("--skill", default="open", help="open, close or open,close")
    p.add_argument("--mode", default="keyframe", help="keyframe, continuous or both")
    p.add_argument("--positives", type=int, default=4)
    p.add_argument("--near-misses", type=int, default=4)
    p.add_argument("--teachers", type=int, default=3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--rate", type=float, default=10.0, help="continuous rate [Hz]")
    p.add_argument("--cloud-points", type=int, default=0, help="also store clouds")
    p.add_argument("--replays", action="store_true", help="save Meshcat replays too")
    p.add_argument(
        "--pcae",
        default=None,
        help="PCAE weights: a file, or task | generic (default: task)",
    )
    p.add_argument("--overwrite", action="store_true")
    p.add_argument("--out", required=True)
    add_options(p, Execution, title=EXECUTION_TITLE, defaults=True)


def _add_dataset(sub: Any) -> None:
    p = sub.add_parser("dataset", help="inspect the demonstration dataset")
    dsub = p.add_subparsers(dest="dataset_command", required=True, metavar="COMMAND")
    s = add_command(
        dsub,
        "summary",
        f"{DATASET}:summary_main",
        help="table of the sets in DIR (like the thesis's Table 5.1)",
    )
    s.add_argument("dir", metavar="DIR", help="directory of *.h5 set files")
    s.add_argument(
        "--json", action="store_true", help='print {"sets": [...], "errors": [...]}'
    )
    b = add_command(
        dsub,
        "build",
        f"{DATASET}:build_main",
        help="record every set of a dataset definition (resumes)",
    )
    b.add_argument("spec", metavar="SPEC", help="e.g. datasets/standard.yaml")
    b.add_argument("--out", required=True, help="dataset directory")
    b.add_argument("--replays", action="store_true", help="save Meshcat replays")
    b.add_argument(
        "--pcae",
        default=None,
        help="PCAE weights: a file, or task | generic (default: task)",
    )
    b.add_argument("--overwrite", action="store_true", help="re-record existing demos")
    add_options(b, Execution, title=EXECUTION_TITLE, defaults=True)
    pl = add_command(
        dsub,
        "plot",
        f"{DATASET}:plot_main",
        help="lid angle over time of one set (PNG)",
    )
    pl.add_argument("dir", metavar="DIR")
    pl.add_argument("--object", required=True)
    pl.add_argument("--skill", required=True, choices=("open", "close"))
    pl.add_argument("--mode", required=True, choices=MODES)
    pl.add_argument("--out", required=True, help="PNG file")
    pl.add_argument("--overwrite", action="store_true")
    f = add_command(
        dsub,
        "features",
        f"{DATASET}:features_main",
        help="VFH / GASD / RGB-CNN / PCAE features of every frame, by re-rendering",
    )
    f.add_argument("dir", metavar="DIR", help="dataset directory")
    f.add_argument(
        "--kinds",
        default=",".join(FEATURES),
        help="comma-separated of pcae, vfh, gasd, rgb (default all)",
    )
    f.add_argument("--object", default=None)
    f.add_argument("--skill", default=None)
    f.add_argument("--mode", default=None, choices=MODES)
    f.add_argument("--max-demos", type=int, default=None, help="per set (for checks)")
    f.add_argument(
        "--pcae",
        default=None,
        help="PCAE weights: a file, or task | generic (default: task)",
    )
    f.add_argument(
        "--overwrite", action="store_true", help="recompute demos already computed"
    )
    f.add_argument("--json", action="store_true", help="no progress bar")


def add_data_commands(sub: Any) -> None:
    """``record`` and ``dataset summary | build | plot | features``."""
    _add_record(sub)
    _add_dataset(sub)
