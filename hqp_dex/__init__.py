"""hqp_dex: dual-arm/hand dexterous manipulation posed as optimisation.

The design follows the DEXMART deliverable D4.2 ("Analysis, design and simulation of
dual-arm/hand control strategies for interactive manipulation", 2011); equations are cited by
their number in it, e.g. "eq. (17)".
"""

from hqp_dex.exceptions import HqpDexError

__version__ = "0.1.0"
__all__ = ["HqpDexError", "__version__"]
