"""The ``lfd-drake`` command line."""

from __future__ import annotations

import argparse
import sys

from lfd_drake import DIAGRAMS_DIR


def _add_render(sub) -> None:
    p = sub.add_parser("render", help="write the camera's RGB, depth and label images")
    p.add_argument("--scenario", default=str(DIAGRAMS_DIR / "box1.scenario.yaml"))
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

    def run(args):
        from lfd_drake.tools.render import render_main

        return render_main(args)

    p.set_defaults(func=run)


def _add_replay(sub) -> None:
    p = sub.add_parser("replay", help="replay a saved trajectory in Meshcat")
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

    def run(args):
        from lfd_drake.sim.replay import replay_main

        return replay_main(args)

    p.set_defaults(func=run)


def _add_bench(sub) -> None:
    p = sub.add_parser("bench", help="benchmarks (JSON with --json)")
    p.add_argument("what", choices=["station", "perception", "rollouts", "train"])
    p.add_argument("--scenario", default=str(DIAGRAMS_DIR / "box1.scenario.yaml"))
    p.add_argument("--seconds", type=float, default=5.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--views", type=int, default=16, help="perception: views each")
    p.add_argument("--pcae", default=None, help="perception: PCAE weights file")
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

    def run(args):
        from lfd_drake.tools.bench import bench_main

        return bench_main(args)

    p.set_defaults(func=run)


def _add_pretrain(sub) -> None:
    p = sub.add_parser(
        "pretrain-pcae", help="pretrain the point cloud autoencoder (skill-agnostic)"
    )
    p.add_argument("--out", default="out/pcae")
    p.add_argument("--per-object", type=int, default=600, help="rendered clouds each")
    p.add_argument("--synthetic", type=int, default=800, help="primitive shapes")
    p.add_argument("--epochs", type=int, default=10)
    p.add_argument("--batch-size", type=int, default=50)
    p.add_argument("--lr", type=float, default=5e-4)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=2)

    def run(args):
        from lfd_drake.tools.pretrain import pretrain_main

        return pretrain_main(args)

    p.set_defaults(func=run)


def _add_record(sub) -> None:
    p = sub.add_parser(
        "record", help="record simulated demonstrations (positives and near-misses)"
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
    p.add_argument("--pcae", default=None, help="PCAE weights (default: shipped)")
    p.add_argument("--overwrite", action="store_true")
    p.add_argument("--out", required=True)
    from lfd_drake.execution import add_backend_arguments

    add_backend_arguments(p)

    def run(args):
        from lfd_drake.demos.recorder import record_main

        return record_main(args)

    p.set_defaults(func=run)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="lfd-drake",
        description="Learning from demonstration on a simulated Panda in Drake.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    _add_render(sub)
    _add_replay(sub)
    _add_bench(sub)
    _add_pretrain(sub)
    from lfd_drake.data.dataset import add_dataset_parser
    from lfd_drake.experiments import add_experiment_parser

    dataset = add_dataset_parser(sub)
    from lfd_drake.data.features import add_features_parser

    add_features_parser(
        next(a for a in dataset._actions if isinstance(a, argparse._SubParsersAction))
    )
    add_experiment_parser(sub)
    _add_record(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    from lfd_drake.execution import exit_on_sigterm
    from lfd_drake.fileio import LockedError

    exit_on_sigterm()
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError, FileExistsError, LockedError) as e:
        print(f"lfd-drake {args.command}: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
