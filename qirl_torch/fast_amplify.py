"""``qirl_torch.fast_amplify`` is :mod:`qirl_torch.backends.fused_amplify` (the name it had before the executors moved to
:mod:`qirl_torch.backends`); the same module object, so attributes set on one are set on both."""

import sys

from .backends import fused_amplify as _module

sys.modules[__name__] = _module
