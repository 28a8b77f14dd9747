"""What is simulated: the Clebsch system, the Euler top, Kirchhoff bodies, ellipsoids."""

from models.clebsch import ClebschSystem
from models.euler_top import EulerTop
from models.kirchhoff import KirchhoffBody

__all__ = ["ClebschSystem", "EulerTop", "KirchhoffBody"]
