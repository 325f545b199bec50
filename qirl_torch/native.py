"""``qirl_torch.native`` is :mod:`qirl_torch.backends.native` (the name it had before the executors moved to
:mod:`qirl_torch.backends`); the same module object, so attributes set on one are set on both."""

import sys

from .backends import native as _module

sys.modules[__name__] = _module
