"""slider-chain: a frictional slider chain on an incline driven by cyclic thermal dilation."""

from .chain import Chain, ChainState, RearrangementError, fixed_amplitude_targets, initial_state
from .envs.registration import register_envs as _register_envs
from .params import ChainParams, validate_two_amp
from .version import __version__

__all__ = ["ChainParams", "validate_two_amp", "Chain", "ChainState", "RearrangementError",
           "fixed_amplitude_targets", "initial_state", "__version__"]

_register_envs()
