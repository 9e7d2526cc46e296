"""Deprecated: moved to :mod:`sb3_xdomain.cdpgella.callbacks`; this path is removed in the next release."""

from sb3_xdomain.common.deprecation import forward_to_new_modules

__getattr__ = forward_to_new_modules(__name__)
