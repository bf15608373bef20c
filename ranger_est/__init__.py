"""ranger_est: state estimation and sensor fusion for the Cornell Ranger.

Subpackages follow the data flow truth -> raw frames -> estimates -> control:
:mod:`ranger_est.model`, :mod:`ranger_est.control`, :mod:`ranger_est.sim`,
:mod:`ranger_est.sensors`, :mod:`ranger_est.fusion`, :mod:`ranger_est.datasets`,
:mod:`ranger_est.reports` and the ``ranger-est`` command in :mod:`ranger_est.cli`.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("ranger_est")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"
