#!/usr/bin/env bash
# Wheel smoke check: the package must work installed, not only from the checkout.
# Builds the wheel from a clean copy of the sources (no stale build/ folder), checks
# that it holds the models, scenarios, dataset definitions and weights, installs it
# into a fresh virtual environment and, from a directory outside the repository,
# builds a station and renders a packaged scenario by name.
#
# Usage: .ci/wheel_check.sh [--full] [WORK_DIR]   (default: a temporary directory)
# By default the venv sees this interpreter's site-packages for the dependencies
# (installed by .ci/run) and gets only the wheel (--no-deps): a few seconds. With
# --full it is a fresh venv that installs torch and the wheel with its dependencies
# from the package index, as the README says (several minutes, mostly downloads).
set -euo pipefail
cd "$(dirname "$0")/.."
repo=$PWD
full=0
if [[ ${1:-} == --full ]]; then
  full=1
  shift
fi
if [[ $# -ge 1 ]]; then
  work=$1
  mkdir -p "$work"
else
  work=$(mktemp -d)
  trap 'rm -rf "$work"' EXIT
fi
py=${PYTHON:-python}

echo "wheel check: building in $work"
rm -rf "$work/src" "$work/wheel" "$work/venv" "$work/run"
mkdir -p "$work/src" "$work/run"
cp -r pyproject.toml README.md lfd_drake models diagrams datasets "$work/src/"
find "$work/src" -name __pycache__ -prune -exec rm -rf {} +
"$py" -m pip wheel --quiet --no-deps --no-build-isolation -w "$work/wheel" "$work/src"
wheel=$(ls "$work"/wheel/lfd_drake-*.whl)

"$py" - "$wheel" <<'EOF'
import sys
import zipfile
from fnmatch import fnmatch

names = zipfile.ZipFile(sys.argv[1]).namelist()
for pattern in (
    "lfd_drake/models/*.sdf",
    "lfd_drake/models/*.dmd.yaml",
    "lfd_drake/models/package.xml",
    "lfd_drake/diagrams/*.scenario.yaml",
    "lfd_drake/datasets/*.yaml",
    "lfd_drake/weights/pcae_task.npz",
    "lfd_drake/weights/pcae_generic.npz",
):
    if not any(fnmatch(n, pattern) for n in names):
        sys.exit(f"wheel check: {sys.argv[1]} has no {pattern}")
print(f"wheel check: {len(names)} files in {sys.argv[1].rsplit('/', 1)[-1]}")
EOF

if [[ $full == 1 ]]; then
  "$py" -m venv "$work/venv"
  # As the README installs: torch's CPU build first, then the package (the wheel).
  "$work/venv/bin/pip" install --quiet torch==2.13.0 "$wheel"
else
  "$py" -m venv --system-site-packages "$work/venv"
  "$work/venv/bin/pip" install --quiet --no-deps "$wheel"
  # The wheel's declared requirements are met by what the venv sees (the venv's
  # own old setuptools may upset other packages: only lfd-drake's lines count).
  problems=$("$work/venv/bin/pip" check || true)
  if grep -i '^lfd[-_]drake ' <<<"$problems"; then
    echo "wheel check: the wheel's requirements are not met" >&2
    exit 1
  fi
fi

cd "$work/run"  # outside the repository: nothing may be found relative to it
"$work/venv/bin/python" - "$repo" <<'EOF'
import sys
from pathlib import Path

import lfd_drake
from lfd_drake import resources

repo = Path(sys.argv[1]).resolve()
package = Path(lfd_drake.__file__).parent
dirs = (resources.models_dir(), resources.diagrams_dir(), resources.datasets_dir())
for d in (package, *dirs):
    if repo in d.resolve().parents:
        sys.exit(f"wheel check: {d} is inside the checkout, not the installed wheel")
print("wheel check: scenarios", ", ".join(resources.scenario_names()))
EOF
"$work/venv/bin/lfd-drake" render --scenario box1 --out "$work/run/box1.png"
test -s "$work/run/box1.png"
echo "wheel check: OK (rendered box1 from the installed wheel)"
