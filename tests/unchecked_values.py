"""Values the API refuses, built anyway: for the tests of the defences behind it.

``Pose``, the record types and ``Cycle`` refuse NaN and infinities on construction
(docs/api.md, "Validation"); the localizers, the merge and the writers still guard against
them, as their second line. :func:`unchecked` builds a frozen dataclass without running its
``__post_init__``, so those guards can be tested with the values they guard against.
"""

from __future__ import annotations

import dataclasses
from typing import Any, TypeVar

T = TypeVar("T")


def unchecked(cls: type[T], *args: Any, **kwargs: Any) -> T:
    """``cls(*args, **kwargs)`` without its validation (no ``__post_init__``): fields in
    order, then by name, the rest at their defaults; values are stored as given (a
    ``Pose``'s theta is not wrapped)."""
    fields = dataclasses.fields(cls)  # type: ignore[arg-type]
    values = dict(zip((f.name for f in fields), args, strict=False))
    values.update(kwargs)
    obj = object.__new__(cls)
    for f in fields:
        if f.name in values:
            v = values[f.name]
        elif f.default is not dataclasses.MISSING:
            v = f.default
        else:
            v = f.default_factory()  # type: ignore[operator]
        object.__setattr__(obj, f.name, v)
    return obj
