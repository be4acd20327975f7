"""Local 3D descriptors: SHOT reference frames, SHOT352 and SHOT-colour (CSHOT1344)."""

from .lrf import shot_lrf
from .shot import CSHOT_LENGTH, SHOT_LENGTH, cshot, shot

__all__ = ["shot_lrf", "shot", "cshot", "SHOT_LENGTH", "CSHOT_LENGTH"]
