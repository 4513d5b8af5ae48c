"""Thin array-backend dispatch: one code path for numpy arrays and torch tensors.

The geometry core is written against the Array API standard. For numpy inputs the numpy
module itself is used as the namespace (numpy >= 2 implements the standard in its main
namespace, and calling it directly avoids a wrapper layer on every small operation); for
anything else :func:`array_api_compat.array_namespace` picks the namespace (for torch:
``array_api_compat.torch``). Nothing here imports torch: a tensor is recognised by the module
of its type, so ``import logogeo`` stays numpy-only.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = [
    "Array",
    "namespace",
    "is_numpy",
    "is_torch",
    "as_float_array",
    "device_of",
    "resolve_dtype",
    "where",
    "make_readonly",
    "any_nan",
]

Array = Any
"""An ``np.ndarray`` or a ``torch.Tensor`` (annotations only; nothing is checked)."""

_SCALARS = (int, float, bool, np.number, np.bool_)


def is_torch(x: object) -> bool:
    """True when ``x`` is a torch tensor (checked without importing torch)."""
    return type(x).__module__.startswith("torch") and hasattr(x, "requires_grad")


def is_numpy(x: object) -> bool:
    """True when ``x`` is a numpy array or a numpy/Python scalar."""
    return isinstance(x, (np.ndarray, *_SCALARS))


def namespace(*xs: object) -> Any:
    """The array namespace shared by ``xs`` (numpy module for numpy and Python scalars).

    Raises ``TypeError`` when numpy arrays and torch tensors are mixed (one namespace per
    operation, as the Array API requires); Python scalars and ``None`` are ignored.
    """
    arrays = [x for x in xs if x is not None and not isinstance(x, (*_SCALARS, list, tuple))]
    if all(isinstance(x, np.ndarray) for x in arrays):
        return np
    import array_api_compat  # lazy: keeps `import logogeo` light

    try:
        return array_api_compat.array_namespace(*arrays)
    except TypeError as exc:
        kinds = sorted({type(x).__module__ + "." + type(x).__name__ for x in arrays})
        raise TypeError(f"cannot mix array types in one operation: {kinds}") from exc


def device_of(x: Array) -> Any:
    """The device of ``x`` (``"cpu"`` for numpy)."""
    if isinstance(x, np.ndarray) or isinstance(x, _SCALARS):
        return "cpu"
    import array_api_compat

    return array_api_compat.device(x)


def resolve_dtype(dtype: Any, like: Array | None) -> tuple[Any, Any, Any]:
    """``(xp, dtype, device)`` for a factory call given ``dtype`` and a ``like`` array.

    ``dtype`` may be a numpy dtype (or ``None``) or a torch dtype. With a torch ``like`` or a
    torch ``dtype`` the result is a torch namespace; a numpy float dtype is mapped onto the
    torch dtype of the same name. ``None`` means ``like.dtype`` or float64.
    """
    torch_dtype = type(dtype).__module__.startswith("torch")
    if like is not None and not isinstance(like, np.ndarray) and not isinstance(like, _SCALARS):
        xp = namespace(like)
        device = device_of(like)
        if dtype is None:
            return xp, like.dtype, device
        if torch_dtype:
            return xp, dtype, device
        return xp, getattr(xp, np.dtype(dtype).name), device
    if torch_dtype:
        import array_api_compat.torch as xp_torch

        return xp_torch, dtype, "cpu"
    if dtype is None:
        dtype = like.dtype if isinstance(like, np.ndarray) else np.float64
    dtype = np.dtype(dtype)
    if dtype.kind != "f":
        raise TypeError(f"Lie group parameters must be a float dtype, got {dtype}")
    return np, dtype, "cpu"


def as_float_array(x: Any, name: str = "input", xp: Any = None) -> tuple[Any, Array]:
    """``(xp, array)``: ``x`` as a floating array of its own backend (ints become float64).

    Lists and Python scalars become numpy arrays. Float dtypes (float32/float64) are kept.
    """
    if xp is None:
        if isinstance(x, np.ndarray):
            xp = np
        elif is_torch(x):
            xp = namespace(x)
        else:
            xp = np
    if xp is np:
        arr = np.asarray(x)
        if arr.dtype.kind != "f":
            if arr.dtype.kind in "biu":
                arr = arr.astype(np.float64)
            else:
                raise TypeError(f"{name}: expected a float array, got dtype {arr.dtype}")
        elif arr.dtype.itemsize < 4:
            arr = arr.astype(np.float32)
        return xp, arr
    if not xp.isdtype(x.dtype, "real floating"):
        x = xp.astype(x, xp.float64)
    return xp, x


def where(xp: Any, cond: Array, a: Any, b: Any) -> Array:
    """``xp.where`` that accepts Python scalars in either branch on every backend."""
    return xp.where(cond, a, b)


def make_readonly(x: Array) -> Array:
    """Mark a numpy array read-only (the Lie types are immutable); tensors pass through."""
    if isinstance(x, np.ndarray):
        x.flags.writeable = False
    return x


def any_nan(xp: Any, x: Array) -> bool:
    """True when ``x`` holds a NaN (a full pass; used in constructors only)."""
    if xp is np:
        return bool(np.isnan(x).any())
    return bool(xp.any(xp.isnan(x)))


def max_abs(xp: Any, x: Array) -> float:
    """``max(|x|)`` as a Python float, for validity checks (outside autograd: no grad warning)."""
    if is_torch(x):
        x = x.detach()
    return float(xp.max(xp.abs(x)))
