"""dlsm-plugin: Distinct Lattice Spring Model for stress waves in jointed rock."""

__version__ = "0.1.0"

from .errors import SceneError  # noqa: E402
from .material import Material, PAPER_ROCK  # noqa: E402
