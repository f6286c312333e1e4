"""tiloop: highly elastic loops settling under gravity in a viscous fluid at low Reynolds number.

Paper units throughout (docs/model.md): length d, force G/N, time tau_b = pi eta d^2 N / G.
"""

from tiloop.model.hydro import Mobility, mobility

__version__ = "0.1.0"
__all__ = ["Mobility", "mobility", "__version__"]
