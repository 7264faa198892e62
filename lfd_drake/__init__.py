"""lfd_drake: learning from demonstration on a simulated Franka Panda in Drake."""

from pathlib import Path

__version__ = "0.1.0"

#: Root of the source checkout / installed package data.
PACKAGE_DIR = Path(__file__).resolve().parent
#: Repository root (holds ``models/`` and ``diagrams/``).
REPO_DIR = PACKAGE_DIR.parent
MODELS_DIR = REPO_DIR / "models"
DIAGRAMS_DIR = REPO_DIR / "diagrams"
DATASETS_DIR = REPO_DIR / "datasets"
