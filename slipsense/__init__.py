"""slipsense: apex-state estimation for SLIP runners from a foot contact switch.

The subpackages are the product's parts: ``hil_sim`` (the SLIP physics and the SIL harness),
``model_export`` (the estimator and its fixed-point export), ``host`` (the CAN protocol, the
logger, the command line). The firmware (C) is built from the source checkout; ``binaries``
finds its host-built programs.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("slipsense")
except PackageNotFoundError:  # running from a checkout that was never installed
    __version__ = "0+unknown"
