"""Attributes a package imports on first use (PEP 562), so that importing it loads none of them."""

from __future__ import annotations

import importlib


def lazy_attributes(package: str, names: dict[str, str], namespace: dict):
    """The module ``__getattr__`` and ``__dir__`` of ``package`` (its ``__name__``) for ``names``
    (attribute -> the relative module that defines it); ``namespace`` (its ``globals()``) keeps
    each attribute once it is imported."""

    def __getattr__(name):
        if name in names:
            value = getattr(importlib.import_module(names[name], package), name)
            namespace[name] = value
            return value
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    def __dir__():
        return sorted(set(namespace) | set(names))

    return __getattr__, __dir__
