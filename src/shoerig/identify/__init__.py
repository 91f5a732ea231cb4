"""Identification: static records, free decays, model selection.

``shoerig.identify`` is both this package and the API function
:func:`shoerig.api.identify`: once the package is imported, Python binds the
name ``identify`` on ``shoerig`` to it, so the package itself is callable and
calling it is calling the API (``shoerig.identify(campaign) -> Identification``).
"""

import sys
import types


class _CallablePackage(types.ModuleType):
    def __call__(self, campaign, **options):
        """:func:`shoerig.api.identify` (see there)."""
        from ..api import identify

        return identify(campaign, **options)


sys.modules[__name__].__class__ = _CallablePackage
