"""dlsm-plugin: Distinct Lattice Spring Model for stress waves in jointed rock."""

__version__ = "0.1.0"

from .errors import SceneError  # noqa: E402
from .material import PAPER_ROCK, Material  # noqa: E402

__all__ = ["PAPER_ROCK", "Material", "SceneError", "__version__"]
