"""The parsers of the tool and data commands: ``render``, ``replay``, ``bench``,
``pretrain-pcae``, ``teach``, ``record`` and ``dataset summary | verify | build |
plot | features | lid-probe``.

Each command is the function that adds its options, decorated with its name and
handler (:func:`lfd_drake.cli.options.command`); its docstring is the command's
help. ``render`` and ``bench`` take their options from
:mod:`lfd_drake.tools.settings`. Cheap to import: the handlers (``"module:function"``,
see :func:`lfd_drake.cli.options.add_command`) are imported when their command
runs.
"""

from __future__ import annotations

import argparse
from typing import Any

from lfd_drake.cli.options import (
    EXECUTION_TITLE,
    add_commands,
    add_options,
    command,
    number,
)
from lfd_drake.experiments.settings import MODES, Execution
from lfd_drake.tools.settings import BENCHMARKS, BenchSettings, RenderSettings

__all__ = ["add_data_commands", "add_tool_commands", "opening"]

#: Where the handlers are.
TOOLS = "lfd_drake.cli.tool_commands"
PRETRAIN = "lfd_drake.tools.pretrain"
DATASET = "lfd_drake.cli.dataset_commands"
#: Help of the ``--pcae`` options of the dataset commands.
PCAE_HELP = (
    "PCAE weights: a file, or task | generic (default: $LFD_DRAKE_PCAE, else generic)"
)


def opening(text: str) -> tuple[str, float]:
    """``--opening NAME=VALUE``: the object's name and its initial opening."""
    name, _, value = text.partition("=")
    try:
        return name, float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expects NAME=VALUE with a number, got '{text}'"
        ) from None


@command("render", f"{TOOLS}:render_main")
def _render(p: argparse.ArgumentParser) -> None:
    """write the camera's RGB, depth and label images"""
    add_options(p, RenderSettings)
    p.add_argument(
        "--opening",
        action="append",
        type=opening,
        metavar="NAME=VALUE",
        help="initial opening of an object, repeatable",
    )


@command("replay", f"{TOOLS}:replay_main")
def _replay(p: argparse.ArgumentParser) -> None:
    """replay a saved trajectory in Meshcat"""
    p.add_argument("file", nargs="?", help="trajectory .npz (omit with --list)")
    p.add_argument("--list", metavar="DIR", help="list trajectory files under DIR")
    p.add_argument("--html", metavar="OUT", help="write a self-contained HTML replay")
    p.add_argument("--overwrite", action="store_true", help="replace OUT")
    p.add_argument(
        "--wait",
        type=number(float),
        default=None,
        help="seconds to keep the live Meshcat up "
        "(default: until Enter, 0 with --html)",
    )


@command("bench", f"{TOOLS}:bench_main")
def _bench(p: argparse.ArgumentParser) -> None:
    """benchmarks (JSON with --json)"""
    p.add_argument("what", choices=BENCHMARKS)
    add_options(p, BenchSettings)
    p.add_argument("--json", action="store_true", help="one JSON object")


@command("pretrain-pcae", f"{PRETRAIN}:pretrain_main")
def _pretrain(p: argparse.ArgumentParser) -> None:
    """pretrain the point cloud autoencoder (skill-agnostic)"""
    p.add_argument("--out", default="out/pcae")
    p.add_argument(
        "--corpus",
        choices=("generic", "task"),
        default="generic",
        help="generic (default, as the shipped default weights): no task object, no "
        "lid (pybullet meshes, needs the pretrain extra); task: box1/box2 views + "
        "primitives",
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


@command("teach", "lfd_drake.tools.teach:teach_main")
def _teach(p: argparse.ArgumentParser) -> None:
    """teach the Panda in the browser (Meshcat): record human demonstrations

    Starts the station in real time with Meshcat and prints its URL: pose sliders
    and keys move the end effector; the buttons Keyframe (keyframe mode), Start /
    Stop (continuous mode), Save, Discard, Reset and Quit record demonstrations,
    labelled by physics and appended to OUT's set files (teacher "human")."""
    p.add_argument(
        "--scenario",
        default=None,
        help="scenario file (default diagrams/OBJECT.scenario.yaml)",
    )
    p.add_argument("--object", default=None, help="object (default the scenario's)")
    p.add_argument("--skill", required=True, choices=("open", "close"))
    p.add_argument("--mode", required=True, choices=MODES)
    p.add_argument("--out", required=True, help="dataset directory")
    p.add_argument("--teacher", required=True, metavar="NAME", help="your name")
    p.add_argument(
        "--rate",
        type=number(float, positive=True),
        default=10.0,
        help="continuous rate [Hz]",
    )
    p.add_argument("--seed", type=number(int), default=0, help="object poses")
    p.add_argument(
        "--goal-model", metavar="DIR", default=None, help="live monitor verdict"
    )
    p.add_argument("--port", type=number(int), default=None, help="Meshcat port")
    p.add_argument(
        "--max-seconds",
        type=number(float, positive=True),
        default=None,
        help="end after this many seconds (default: at Quit)",
    )
    p.add_argument(
        "--max-saves",
        type=number(int, min=1),
        default=None,
        help="end after this many saved demos (default: at Quit)",
    )
    _pcae(p)


def add_tool_commands(sub: Any) -> None:
    """``render``, ``replay``, ``bench``, ``pretrain-pcae``, ``teach``."""
    add_commands(sub, (_render, _replay, _bench, _pretrain, _teach))


# ------------------------------------------------------------ shared data options


def _pcae(p: argparse.ArgumentParser) -> None:
    p.add_argument("--pcae", default=None, help=PCAE_HELP)


def _overwrite(p: argparse.ArgumentParser, help: str | None = None) -> None:
    p.add_argument("--overwrite", action="store_true", help=help)


def _recording(p: argparse.ArgumentParser, out_help: str | None) -> None:
    """The options of the commands that record demos (``record``, ``dataset
    build``): where, replays, PCAE weights, overwriting and the execution."""
    p.add_argument("--out", required=True, help=out_help)
    p.add_argument("--replays", action="store_true", help="save Meshcat replays too")
    _pcae(p)
    _overwrite(p, "re-record existing demos")
    add_options(p, Execution, title=EXECUTION_TITLE, defaults=True)


@command("record", f"{DATASET}:record_main")
def _record(p: argparse.ArgumentParser) -> None:
    """record simulated demonstrations (positives and near-misses)"""
    p.add_argument("--object", default="box1", help="comma-separated, e.g. box1,box2")
    p.add_argument("--skill", default="open", help="open, close, pour or open,close")
    p.add_argument(
        "--mode",
        default="keyframe",
        help="keyframe, continuous or keyframe,continuous",
    )
    p.add_argument("--positives", type=number(int), default=4)
    p.add_argument("--near-misses", type=number(int), default=4)
    p.add_argument("--teachers", type=number(int, min=1), default=3)
    p.add_argument("--seed", type=number(int), default=0)
    p.add_argument(
        "--rate",
        type=number(float, positive=True),
        default=10.0,
        help="continuous rate [Hz]",
    )
    p.add_argument(
        "--cloud-points", type=number(int), default=0, help="also store clouds"
    )
    _recording(p, "dataset directory")


@command("summary", f"{DATASET}:summary_main")
def _summary(p: argparse.ArgumentParser) -> None:
    """table of the sets in DIR (like the thesis's Table 5.1)"""
    p.add_argument("dir", metavar="DIR", help="directory of *.h5 set files")
    p.add_argument(
        "--json", action="store_true", help='print {"sets": [...], "errors": [...]}'
    )


@command("verify", f"{DATASET}:verify_main")
def _verify(p: argparse.ArgumentParser) -> None:
    """read everything in DIR, checking it for damage (exit 1 if any)"""
    p.add_argument("dir", metavar="DIR", help="dataset directory")


@command("build", f"{DATASET}:build_main")
def _build(p: argparse.ArgumentParser) -> None:
    """record every set of a dataset definition (resumes)"""
    p.add_argument(
        "spec",
        metavar="SPEC",
        help="a packaged definition (small, standard) or a definition file",
    )
    _recording(p, "dataset directory")


@command("plot", f"{DATASET}:plot_main")
def _plot(p: argparse.ArgumentParser) -> None:
    """lid angle over time of one set (PNG)"""
    p.add_argument("dir", metavar="DIR")
    p.add_argument("--object", required=True)
    p.add_argument("--skill", required=True, choices=("open", "close"))
    p.add_argument("--mode", required=True, choices=MODES)
    p.add_argument("--out", required=True, help="PNG file")
    _overwrite(p)


@command("features", f"{DATASET}:features_main")
def _features(p: argparse.ArgumentParser) -> None:
    """VFH / GASD / RGB-CNN / PCAE features of every frame, by re-rendering"""
    p.add_argument("dir", metavar="DIR", help="dataset directory")
    p.add_argument(
        "--kinds",
        default="pcae,vfh,gasd,rgb",
        help="comma-separated of pcae, vfh, gasd, rgb (default these four), "
        "pcae_generic, pcae_task (a named PCAE variant's features)",
    )
    p.add_argument("--object", default=None)
    p.add_argument("--skill", default=None)
    p.add_argument("--mode", default=None, choices=MODES)
    p.add_argument(
        "--max-demos",
        type=number(int, min=1),
        default=None,
        help="per set (for checks)",
    )
    _pcae(p)
    _overwrite(p, "recompute demos already computed")
    p.add_argument("--json", action="store_true", help="no progress bar")


@command("lid-probe", f"{DATASET}:lid_probe_main")
def _lid_probe(p: argparse.ArgumentParser) -> None:
    """how much of the lid angle PCA finds in each feature kind (PC1 share, R²)"""
    p.add_argument("dir", metavar="DIR", help="dataset directory")
    p.add_argument(
        "--set", required=True, help="object_skill_mode, e.g. box1_open_continuous"
    )
    p.add_argument(
        "--kinds",
        default="pcae",
        help="comma-separated feature kinds (dataset features)",
    )
    p.add_argument("--label", default="positive", choices=("positive", "near_miss"))
    p.add_argument("--json", action="store_true", help="one JSON object")


def add_data_commands(sub: Any) -> None:
    """``record`` and ``dataset summary | verify | build | plot | features``."""
    add_commands(sub, (_record,))
    p = sub.add_parser("dataset", help="inspect the demonstration dataset")
    dsub = p.add_subparsers(dest="dataset_command", required=True, metavar="COMMAND")
    add_commands(dsub, (_summary, _verify, _build, _plot, _features, _lid_probe))
