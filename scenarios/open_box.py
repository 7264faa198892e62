"""Open the lid of box1 with the Panda, end to end.

Today (station stage) this runs the scripted reference motion through the full
station (physics, controller, camera) and writes what a person checks: the camera's
view, the lid angle over time, a Meshcat HTML replay and ``summary.json``. The
learning stages (demonstrations -> goal model -> learned reward -> PI2-ES-Cov) plug
in here as they land (see the README's status table).

    python scenarios/open_box.py --out out/open_box [--meshcat] [--seed 0]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from lfd_drake import DIAGRAMS_DIR
from lfd_drake.scenario import LoadScenario


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/open_box")
    parser.add_argument("--scenario", default=str(DIAGRAMS_DIR / "box1.scenario.yaml"))
    parser.add_argument("--object", default="box1")
    parser.add_argument("--skill", default="open", choices=["open", "close"])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--meshcat", action="store_true", help="show it live")
    parser.add_argument("--overwrite", action="store_true")
    args = parser.parse_args(argv)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from pydrake.geometry import StartMeshcat

    from lfd_drake.episode import EpisodeRunner
    from lfd_drake.render import CaptureCameraImages, SaveCameraFigure
    from lfd_drake.replay import ReplayInMeshcat

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    scenario = LoadScenario(filename=args.scenario)
    meshcat = StartMeshcat() if args.meshcat else None
    runner = EpisodeRunner(scenario, meshcat=meshcat, include_cameras=True)
    result = runner.RunScripted(
        args.object, args.skill, rng=np.random.default_rng(args.seed)
    )
    traj = result.trajectory.save(
        out / f"{args.skill}_scripted.npz", overwrite=args.overwrite
    )
    html = ReplayInMeshcat(
        result.trajectory,
        meshcat or StartMeshcat(),
        html_out=out / f"{args.skill}_scripted.html",
        overwrite=args.overwrite,
    )
    start = 0.0 if args.skill == "open" else 2.0
    images = CaptureCameraImages(
        scenario, seed=args.seed, openings={args.object: start}
    )
    png = SaveCameraFigure(images, out / "camera.png", title=f"{args.object} at start")

    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(result.opening_times, result.openings[args.object])
    ax.set_xlabel("time [s]")
    ax.set_ylabel(f"{args.object} lid angle [rad]")
    ax.set_title(f"scripted {args.skill}")
    ax.grid(True)
    fig.tight_layout()
    fig.savefig(out / "lid_angle.png", dpi=90)
    plt.close(fig)

    final = result.final_opening[args.object]
    success = final > 1.2 if args.skill == "open" else final < 0.1
    summary = {
        "object": args.object,
        "skill": args.skill,
        "policy": "scripted",
        "final_lid_angle": round(final, 4),
        "success": bool(success),
        "object_displacement_m": round(result.object_displacement[args.object], 5),
        "sim_seconds": round(result.sim_seconds, 2),
        "wall_seconds": round(result.wall_seconds, 2),
        "replays": [str(html)],
        "trajectory": str(traj),
        "figures": [str(png), str(out / "lid_angle.png")],
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    print(json.dumps(summary, indent=2))
    return 0 if success else 1


if __name__ == "__main__":
    sys.exit(main())
