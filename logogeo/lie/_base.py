"""Typed abstract bases for the matrix Lie groups SO(2), SE(2), SO(3), SE(3).

Design (after jaxlie): each group is an immutable value holding ONE array field, its
parameters; every operation is written once against the Array API, so the same code runs on
numpy arrays and torch tensors (float32 or float64, any device, autograd flowing through).

Storage layout. The parameters are stored *component-first*: ``_data`` has shape
``(P, *batch)`` where ``P`` is the number of parameters (SO3: 4 = w, x, y, z; SE3: 7 =
w, x, y, z, tx, ty, tz; SO2: 2 = cos, sin; SE2: 4 = cos, sin, x, y). Every kernel works on the
unstacked components ``_data[i]`` (contiguous arrays of the batch shape), which is several times
faster than working on a ``(..., P)`` layout (see docs/performance.md). The public API only ever
shows batch-last shapes: ``.parameters`` is ``(*batch, P)``, tangents are ``(*batch, k)``,
matrices ``(*batch, n + 1, n + 1)``.

Kernels (``_k_*`` class methods) take and return *lists of components*; the SE(n) kernels are
written once, in :class:`SEBase`, in terms of the rotation group's kernels plus two hooks,
``_k_exp_V`` (rotation exp and ``V(omega) @ v``) and ``_k_log_Vinv`` (rotation log and
``V(omega)^-1 @ t``).

Conventions: ``a @ b`` composes (``T_a_c = T_a_b @ T_b_c``); ``T_a_b @ p_b = p_a``; tangent
vectors of SE(n) are ordered (v, omega); ``exp`` of a tangent ``xi`` is ``expm(hat(xi))`` and
perturbations are applied on the right in :meth:`LieGroup.interpolate` and
:meth:`LieGroup.between` (``a.between(b) = a^-1 @ b``).
"""

from __future__ import annotations

import abc
import math
from collections.abc import Sequence
from typing import Any, ClassVar, TypeVar

import numpy as np

from logogeo._array import (
    Array,
    any_nan,
    as_float_array,
    device_of,
    make_readonly,
    max_abs,
    namespace,
    resolve_dtype,
)

G = TypeVar("G", bound="LieGroup")
Comps = list  # a list of component arrays, each of the batch shape (or broadcastable to it)


def stack0(xp: Any, comps: Sequence[Array]) -> Array:
    """Stack components on a new leading axis, broadcasting them to one shape first."""
    shapes = {tuple(c.shape) for c in comps}
    if len(shapes) > 1:
        comps = xp.broadcast_arrays(*comps)
    return xp.stack(list(comps), axis=0)


def stack_last(xp: Any, comps: Sequence[Array]) -> Array:
    """Stack components on a new trailing axis (public batch-last layout)."""
    shapes = {tuple(c.shape) for c in comps}
    if len(shapes) > 1:
        comps = xp.broadcast_arrays(*comps)
    return xp.stack(list(comps), axis=-1)


def matrix_from_rows(xp: Any, rows: Sequence[Sequence[Array]]) -> Array:
    """``(..., r, c)`` matrix from a row-major nested list of component arrays."""
    flat = [c for row in rows for c in row]
    shapes = {tuple(c.shape) for c in flat}
    if len(shapes) > 1:
        flat = list(xp.broadcast_arrays(*flat))
    ncol = len(rows[0])
    out = xp.stack(flat, axis=-1)
    return xp.reshape(out, (*out.shape[:-1], len(rows), ncol))


CHUNK = 8192
"""Batch elements per block in :func:`run_kernel` on numpy (64 KiB float64 temporaries)."""


def _batch_shape(x: Array, first: bool) -> tuple[int, ...]:
    return tuple(x.shape[1:]) if first else tuple(x.shape[:-1])


def run_kernel(xp: Any, fn: Any, inputs: Sequence[tuple[Array, bool]], n_out: int, out_first: bool) -> Array:
    """Run a component kernel ``fn(*component_lists) -> components`` and stack its result.

    ``inputs`` are ``(array, first)`` pairs: components along axis 0 (group data, ``first``) or
    along the last axis (tangents, points). The result stacks the ``n_out`` output components on
    axis 0 (``out_first``) or on the last axis.

    On numpy, large batches run in cache-sized blocks of :data:`CHUNK` elements written into one
    preallocated output: the kernels are long chains of elementwise operations, and keeping
    their temporaries in L2 makes them 2-4x faster than whole-array passes (docs/performance.md).
    The kernel is the same code either way; torch tensors always take the single pass (autograd).
    """
    shapes = [_batch_shape(a, f) for a, f in inputs]
    bshape = shapes[0] if len(set(shapes)) == 1 else np.broadcast_shapes(*shapes)
    numel = math.prod(bshape)
    if xp is not np or numel <= 2 * CHUNK or any(s != bshape and math.prod(s) != 1 for s in shapes):
        comps = [[a[i] for i in range(a.shape[0])] if f else [a[..., i] for i in range(a.shape[-1])] for a, f in inputs]
        res = fn(*comps)
        return stack0(xp, res) if out_first else stack_last(xp, res)
    flat = []
    for (a, f), s in zip(inputs, shapes):
        m = numel if s == bshape else 1
        flat.append((a.reshape(a.shape[0], m) if f else a.reshape(m, a.shape[-1]), f, m == 1))
    dtype = np.result_type(*(a for a, _, _ in flat))
    out = np.empty((n_out, numel) if out_first else (numel, n_out), dtype=dtype)
    for start in range(0, numel, CHUNK):
        sl = slice(start, min(start + CHUNK, numel))
        comps = []
        for a, f, one in flat:
            if f:
                comps.append([row if one else row[sl] for row in a])
            else:
                blk = a if one else a[sl]
                comps.append([blk[:, i] for i in range(blk.shape[1])])
        res = fn(*comps)
        if out_first:
            for i, r in enumerate(res):
                out[i, sl] = r
        else:
            for i, r in enumerate(res):
                out[sl, i] = r
    return out.reshape((n_out, *bshape) if out_first else (*bshape, n_out))


def check_last_dim(x: Array, n: int, what: str) -> None:
    """Raise a ValueError naming the expected ``(..., n)`` shape."""
    if x.ndim < 1 or x.shape[-1] != n:
        raise ValueError(f"{what}: expected shape (..., {n}), got {tuple(x.shape)}")


def check_matrix_shape(x: Array, n: int, what: str) -> None:
    if x.ndim < 2 or tuple(x.shape[-2:]) != (n, n):
        raise ValueError(f"{what}: expected shape (..., {n}, {n}), got {tuple(x.shape)}")


def check_finite(xp: Any, x: Array, what: str) -> None:
    """Raise ValueError when ``x`` holds a NaN or an infinity (constructors only: a full pass)."""
    if any_nan(xp, x):
        raise ValueError(f"{what}: input contains NaN")
    finite = np.isfinite(x).all() if xp is np else xp.all(xp.isfinite(x))
    if not bool(finite):
        raise ValueError(f"{what}: input contains inf (values must be finite)")


class LieGroup(abc.ABC):
    """Abstract base of an immutable, batched matrix Lie group element.

    Subclasses set the class constants and implement the component kernels. Construct values
    through the class methods (``identity``, ``exp``, ``from_matrix``, group-specific
    ``from_*``); ``G(params)`` takes the parameters in the public layout ``(..., P)``.
    """

    __slots__ = ("_data",)
    __array_ufunc__ = None  # make `ndarray @ group` defer to us (and fail clearly)

    param_dim: ClassVar[int]
    """Number of stored parameters P."""
    tangent_dim: ClassVar[int]
    """Dimension of the tangent space (degrees of freedom)."""
    matrix_dim: ClassVar[int]
    """Size of the homogeneous matrix (2 for SO2, 3 for SE2 and SO3, 4 for SE3)."""
    space_dim: ClassVar[int]
    """Dimension of the points the group acts on (2 or 3)."""
    _identity_params: ClassVar[tuple[float, ...]]
    _param_names: ClassVar[str]

    _data: Array

    # ------------------------------------------------------------------ construction
    def __init__(self, parameters: Array) -> None:
        """Wrap parameters given in the public layout ``(..., P)`` (copied, not normalised)."""
        xp, p = as_float_array(parameters, f"{type(self).__name__}(parameters)")
        check_last_dim(p, self.param_dim, f"{type(self).__name__}(parameters) [{self._param_names}]")
        data = xp.stack([p[..., i] for i in range(self.param_dim)], axis=0)
        object.__setattr__(self, "_data", make_readonly(data))

    @classmethod
    def _wrap(cls: type[G], data: Array) -> G:
        """Wrap component-first data ``(P, *batch)`` without copying or checking."""
        obj = object.__new__(cls)
        object.__setattr__(obj, "_data", make_readonly(data))
        return obj

    @classmethod
    def _from_comps(cls: type[G], xp: Any, comps: Sequence[Array]) -> G:
        return cls._wrap(stack0(xp, comps))

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError(f"{type(self).__name__} is immutable")

    def __delattr__(self, name: str) -> None:
        raise AttributeError(f"{type(self).__name__} is immutable")

    def __reduce__(self) -> tuple[Any, tuple[Array]]:
        return (type(self)._wrap, (self._data,))

    @classmethod
    def identity(cls: type[G], shape: int | Sequence[int] = (), dtype: Any = None, like: Array | None = None) -> G:
        """The identity element, broadcast to batch ``shape``.

        ``dtype`` defaults to float64 (or ``like.dtype``); pass a torch tensor as ``like`` (or a
        torch dtype) for a torch result on that tensor's device.
        """
        xp, dt, device = resolve_dtype(dtype, like)
        shape = (shape,) if isinstance(shape, int) else tuple(shape)
        data = xp.zeros((cls.param_dim, *shape), dtype=dt, device=device)
        if xp is np:
            for i, v in enumerate(cls._identity_params):
                if v:
                    data[i] = v
        else:
            vals = xp.asarray(cls._identity_params, dtype=dt, device=device)
            data = data + xp.reshape(vals, (cls.param_dim, *([1] * len(shape))))
        return cls._wrap(data)

    @classmethod
    def exp(cls: type[G], tangent: Array) -> G:
        """Exponential map: ``expm(hat(tangent))`` for ``tangent`` of shape ``(..., k)``."""
        xp, x = as_float_array(tangent, f"{cls.__name__}.exp")
        check_last_dim(x, cls.tangent_dim, f"{cls.__name__}.exp(tangent)")
        return cls._wrap(run_kernel(xp, lambda t: cls._k_exp(xp, t), [(x, False)], cls.param_dim, True))

    @classmethod
    def stack(cls: type[G], elements: Sequence[G], axis: int = 0) -> G:
        """Stack elements of equal batch shape along a new batch axis."""
        elements = list(elements)
        if not elements:
            raise ValueError(f"{cls.__name__}.stack: need at least one element")
        for e in elements:
            if not isinstance(e, cls):
                raise TypeError(f"{cls.__name__}.stack: got a {type(e).__name__}")
        xp = namespace(*(e._data for e in elements))
        nd = elements[0]._data.ndim
        ax = axis + 1 if axis >= 0 else axis + nd + 1
        if not 1 <= ax <= nd:
            raise ValueError(f"{cls.__name__}.stack: axis {axis} out of range for batch ndim {nd - 1}")
        return cls._wrap(xp.stack([e._data for e in elements], axis=ax))

    @classmethod
    def concatenate(cls: type[G], elements: Sequence[G], axis: int = 0) -> G:
        """Concatenate elements along an existing batch axis."""
        elements = list(elements)
        if not elements:
            raise ValueError(f"{cls.__name__}.concatenate: need at least one element")
        xp = namespace(*(e._data for e in elements))
        nd = elements[0]._data.ndim
        if nd < 2:
            raise ValueError(f"{cls.__name__}.concatenate: elements have no batch axis")
        ax = axis + 1 if axis >= 0 else axis + nd
        return cls._wrap(xp.concat([e._data for e in elements], axis=ax))

    # ------------------------------------------------------------------ properties
    @property
    def parameters(self) -> Array:
        """The parameters in the public layout ``(*batch, P)`` (a read-only view)."""
        xp = namespace(self._data)
        return xp.moveaxis(self._data, 0, -1)

    @property
    def shape(self) -> tuple[int, ...]:
        """The batch shape."""
        return tuple(self._data.shape[1:])

    @property
    def ndim(self) -> int:
        return self._data.ndim - 1

    @property
    def dtype(self) -> Any:
        return self._data.dtype

    @property
    def device(self) -> Any:
        from logogeo._array import device_of

        return device_of(self._data)

    def astype(self: G, dtype: Any) -> G:
        """A copy with parameters cast to ``dtype`` (same backend)."""
        xp = namespace(self._data)
        if xp is not np and not type(dtype).__module__.startswith("torch"):
            dtype = getattr(xp, np.dtype(dtype).name)
        return type(self)._wrap(xp.astype(self._data, dtype))

    def _comps(self) -> list[Array]:
        d = self._data
        return [d[i] for i in range(self.param_dim)]

    def __len__(self) -> int:
        if self._data.ndim < 2:
            raise TypeError(f"len() of an unbatched {type(self).__name__}")
        return int(self._data.shape[1])

    def __getitem__(self: G, index: Any) -> G:
        if self._data.ndim < 2:
            raise TypeError(f"cannot index an unbatched {type(self).__name__}")
        if not isinstance(index, tuple):
            index = (index,)
        return type(self)._wrap(self._data[(slice(None), *index)])

    def __iter__(self):  # type: ignore[no-untyped-def]
        for i in range(len(self)):
            yield self[i]

    def __repr__(self) -> str:
        name = type(self).__name__
        d = self._data
        backend = "numpy" if isinstance(d, np.ndarray) else type(d).__module__.split(".")[0]
        dt = str(d.dtype).replace("torch.", "")
        if self.ndim == 0:
            vals = np.asarray(d.detach().cpu() if hasattr(d, "detach") else d).tolist()
            body = ", ".join(f"{v:.6g}" for v in vals)
            return f"{name}({self._param_names}=[{body}], dtype={dt}, backend={backend})"
        return f"{name}(shape={self.shape}, {self._param_names}, dtype={dt}, backend={backend}, device={self.device})"

    # ------------------------------------------------------------------ group operations
    def __matmul__(self, other: Any) -> Any:
        if isinstance(other, LieGroup):
            if type(other) is not type(self):
                raise TypeError(f"cannot compose {type(self).__name__} with {type(other).__name__}")
            return self.compose(other)
        return self.act(other)

    def __rmatmul__(self, other: Any) -> Any:
        raise TypeError(f"{type(other).__name__} @ {type(self).__name__} is not defined; write group @ points")

    def compose(self: G, other: G) -> G:
        """``self @ other`` (broadcasting batch shapes)."""
        xp = namespace(self._data, other._data)
        k = self._k_compose
        return type(self)._wrap(run_kernel(xp, lambda a, b: k(xp, a, b), [(self._data, True), (other._data, True)],
                                           self.param_dim, True))

    def inverse(self: G) -> G:
        """The group inverse."""
        xp = namespace(self._data)
        k = self._k_inverse
        return type(self)._wrap(run_kernel(xp, lambda a: k(xp, a), [(self._data, True)], self.param_dim, True))

    def act(self, points: Array) -> Array:
        """Apply to points of shape ``(..., space_dim)`` (batch shapes broadcast)."""
        n = self.space_dim
        if isinstance(points, (list, tuple)):
            points = np.asarray(points, dtype=np.float64)
        xp = namespace(self._data, points)
        _, p = as_float_array(points, f"{type(self).__name__} @ points", xp=xp)
        check_last_dim(p, n, f"{type(self).__name__} @ points")
        if self._data.ndim == 1 and p.ndim > 1:
            # one pose, many points: a (n, n) matrix product (BLAS) beats the component kernel
            dt = xp.result_type(self._data, p)
            rows = self._k_affine_rows(xp, self._comps())
            M = xp.astype(matrix_from_rows(xp, [r[:n] for r in rows]), dt)
            flat = xp.astype(xp.reshape(p, (-1, n)), dt)
            out = xp.matmul(flat, xp.matrix_transpose(M) if xp is not np else M.T)
            if len(rows[0]) > n:
                out = out + xp.astype(xp.stack([r[n] for r in rows], axis=0), dt)
            return xp.reshape(out, p.shape)
        k = self._k_apply
        return run_kernel(xp, lambda a, q: k(xp, a, q), [(self._data, True), (p, False)], n, False)

    def log(self) -> Array:
        """Logarithm map: the tangent ``(*batch, k)`` with ``exp(log(g)) == g``.

        Rotation angles are returned in ``[0, pi]`` (the double cover of SO3 is resolved).
        """
        xp = namespace(self._data)
        k = self._k_log
        return run_kernel(xp, lambda a: k(xp, a), [(self._data, True)], self.tangent_dim, False)

    def as_matrix(self) -> Array:
        """The homogeneous matrix ``(*batch, matrix_dim, matrix_dim)``."""
        xp = namespace(self._data)
        k, m = self._k_matrix, self.matrix_dim

        def kernel(a: Comps) -> Comps:
            rows = k(xp, a)
            return [c for row in rows for c in row]

        out = run_kernel(xp, kernel, [(self._data, True)], m * m, False)
        return xp.reshape(out, (*out.shape[:-1], m, m))

    def normalize(self: G) -> G:
        """Project the parameters back onto the group (unit quaternion / unit complex)."""
        xp = namespace(self._data)
        k = self._k_normalize
        return type(self)._wrap(run_kernel(xp, lambda a: k(xp, a), [(self._data, True)], self.param_dim, True))

    def between(self: G, other: G) -> G:
        """``self.inverse() @ other``: ``other`` expressed in ``self``'s frame (manif's ⊖)."""
        xp = namespace(self._data, other._data)
        ki, kc = self._k_inverse, self._k_compose
        return type(self)._wrap(run_kernel(xp, lambda a, b: kc(xp, ki(xp, a), b),
                                           [(self._data, True), (other._data, True)], self.param_dim, True))

    def interpolate(self: G, other: G, t: Any) -> G:
        """Geodesic interpolation ``self @ exp(t * log(self^-1 @ other))``; t=0 -> self, 1 -> other.

        ``t`` is a scalar or an array broadcasting against the batch shape.
        """
        delta = self.between(other).log()
        xp = namespace(delta)
        if not isinstance(t, (int, float)):
            _, t = as_float_array(t, "interpolate(t)", xp=xp)
            t = t[..., None]
        return self @ type(self).exp(delta * t)

    def plus(self: G, tangent: Array) -> G:
        """Right-plus ``self @ exp(tangent)`` (manif's ⊕)."""
        return self @ type(self).exp(tangent)

    def minus(self: G, other: G) -> Array:
        """Right-minus ``log(other^-1 @ self)`` (manif's ⊖), so ``other.plus(self.minus(other)) == self``."""
        return other.between(self).log()

    @abc.abstractmethod
    def adjoint(self) -> Array:
        """The adjoint matrix ``(*batch, k, k)``: ``g @ exp(xi) @ g^-1 == exp(Ad(g) @ xi)``."""

    # ------------------------------------------------------------------ kernels
    @classmethod
    @abc.abstractmethod
    def _k_compose(cls, xp: Any, a: Comps, b: Comps) -> Comps: ...

    @classmethod
    @abc.abstractmethod
    def _k_inverse(cls, xp: Any, a: Comps) -> Comps: ...

    @classmethod
    @abc.abstractmethod
    def _k_apply(cls, xp: Any, a: Comps, p: Comps) -> Comps: ...

    @classmethod
    @abc.abstractmethod
    def _k_exp(cls, xp: Any, tangent: Comps) -> Comps: ...

    @classmethod
    @abc.abstractmethod
    def _k_log(cls, xp: Any, a: Comps) -> Comps: ...

    @classmethod
    @abc.abstractmethod
    def _k_affine_rows(cls, xp: Any, a: Comps) -> list[list[Array]]:
        """Rows ``[R | t]`` (``space_dim`` rows) of the action, as components."""

    @classmethod
    @abc.abstractmethod
    def _k_normalize(cls, xp: Any, a: Comps) -> Comps: ...

    @classmethod
    def _k_matrix(cls, xp: Any, a: Comps) -> list[list[Array]]:
        rows = cls._k_affine_rows(xp, a)
        if len(rows[0]) == len(rows):  # pure rotation
            return rows
        z = xp.zeros_like(rows[0][0])
        return [*rows, [z] * cls.space_dim + [z + 1.0]]


class SOBase(LieGroup):
    """Base of the rotation groups; adds the hooks the SE(n) algorithms need."""

    __slots__ = ()

    @classmethod
    @abc.abstractmethod
    def _k_exp_V(cls, xp: Any, omega: Comps, v: Comps) -> tuple[Comps, Comps]:
        """``(exp(omega) components, V(omega) @ v)``; V is the left Jacobian of SO(n)."""

    @classmethod
    @abc.abstractmethod
    def _k_log_Vinv(cls, xp: Any, a: Comps, t: Comps) -> tuple[Comps, Comps]:
        """``(log(a), V(log(a))^-1 @ t)``."""

    @classmethod
    @abc.abstractmethod
    def from_matrix(cls, matrix: Array, project: bool = False, atol: float | None = None) -> Any: ...

    @classmethod
    @abc.abstractmethod
    def sample_uniform(cls, rng: Any = None, shape: int | Sequence[int] = (), dtype: Any = None,
                       like: Array | None = None) -> Any: ...


def default_atol(dtype: Any) -> float:
    """Tolerance for accepting a matrix as a rotation: 1e-5 (float64) or 1e-4 (float32)."""
    return 1e-4 if "32" in str(dtype) or "16" in str(dtype) else 1e-5


def draw(rng: Any, kind: str, shape: tuple[int, ...], dtype: Any, like: Array | None) -> Array:
    """Draw ``normal`` or ``uniform`` [-1, 1) samples from a numpy or torch generator."""
    if rng is not None and type(rng).__module__.startswith("torch"):
        import torch

        xp, dt, device = resolve_dtype(
            dtype if dtype is not None else (like.dtype if like is not None else torch.float64), like)
        if kind == "normal":
            return torch.randn(shape, generator=rng, dtype=dt, device=rng.device).to(device)
        return (torch.rand(shape, generator=rng, dtype=dt, device=rng.device) * 2 - 1).to(device)
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    xp, dt, device = resolve_dtype(dtype, like)
    x = gen.standard_normal(shape) if kind == "normal" else gen.uniform(-1.0, 1.0, shape)
    if xp is np:
        return x.astype(dt)
    return xp.asarray(x, dtype=dt, device=device)


class SEBase(LieGroup):
    """SE(n) = SO(n) ⋉ R^n, written once for SE2 and SE3 in terms of the rotation kernels.

    Parameters: the rotation's parameters followed by the translation. Tangent: ``(v, omega)``.
    """

    __slots__ = ()
    Rot: ClassVar[type[SOBase]]

    # ---- split helpers
    @classmethod
    def _split(cls, a: Comps) -> tuple[Comps, Comps]:
        k = cls.Rot.param_dim
        return a[:k], a[k:]

    @property
    def rotation(self) -> Any:
        """The rotation part (an SO2 / SO3 of the same batch shape)."""
        return self.Rot._wrap(self._data[: self.Rot.param_dim])

    @property
    def translation(self) -> Array:
        """The translation ``(*batch, n)``: the origin of the child frame in the parent frame."""
        xp = namespace(self._data)
        return xp.moveaxis(self._data[self.Rot.param_dim :], 0, -1)

    @classmethod
    def from_rotation_translation(cls, rotation: SOBase, translation: Array) -> Any:
        """From a rotation element and a translation ``(..., n)`` (batch shapes broadcast)."""
        if not isinstance(rotation, cls.Rot):
            raise TypeError(f"{cls.__name__}.from_rotation_translation: expected a {cls.Rot.__name__}, "
                            f"got {type(rotation).__name__}")
        xp = namespace(rotation._data, translation)
        _, t = as_float_array(translation, f"{cls.__name__} translation", xp=xp)
        check_last_dim(t, cls.space_dim, f"{cls.__name__}.from_rotation_translation(translation)")
        return cls._from_comps(xp, [*rotation._comps(), *(t[..., i] for i in range(cls.space_dim))])

    @classmethod
    def from_translation(cls, translation: Array) -> Any:
        """A pure translation ``(..., n)``."""
        xp, t = as_float_array(translation, f"{cls.__name__}.from_translation")
        check_last_dim(t, cls.space_dim, f"{cls.__name__}.from_translation")
        rot = cls.Rot.identity(t.shape[:-1], dtype=t.dtype if xp is np else None, like=None if xp is np else t)
        return cls.from_rotation_translation(rot, t)

    @classmethod
    def from_matrix(cls, matrix: Array, project: bool = False, atol: float | None = None) -> Any:
        """From homogeneous matrices ``(..., n+1, n+1)``.

        Raises ValueError when the rotation block is not a rotation (orthonormality or
        determinant off by more than ``atol``) or the last row is not ``[0 ... 0 1]``, unless
        ``project=True``: then the rotation block is projected onto the group (SVD) and the last
        row is ignored.
        """
        xp, M = as_float_array(matrix, f"{cls.__name__}.from_matrix")
        n = cls.space_dim
        check_matrix_shape(M, n + 1, f"{cls.__name__}.from_matrix")
        check_finite(xp, M, f"{cls.__name__}.from_matrix")
        if not project:
            tol = default_atol(M.dtype) if atol is None else atol
            err = 0.0
            if math.prod(M.shape[:-2]) > 0:
                expect = xp.asarray([0.0] * n + [1.0], dtype=M.dtype, device=device_of(M))
                err = max_abs(xp, M[..., n, :] - expect)
            if err > tol:
                raise ValueError(f"{cls.__name__}.from_matrix: last row must be [0 ... 0 1] (max deviation {err:.3g} "
                                 f"> atol {tol:.3g}); pass project=True to ignore it")
        rot = cls.Rot.from_matrix(M[..., :n, :n], project=project, atol=atol)
        return cls.from_rotation_translation(rot, M[..., :n, n])

    @classmethod
    def sample_uniform(cls, rng: Any = None, shape: int | Sequence[int] = (), dtype: Any = None,
                       like: Array | None = None) -> Any:
        """Uniform rotation (Haar measure) and translation uniform in ``[-1, 1)^n``."""
        if rng is None or isinstance(rng, int):
            rng = np.random.default_rng(rng)
        shape = (shape,) if isinstance(shape, int) else tuple(shape)
        rot = cls.Rot.sample_uniform(rng, shape, dtype=dtype, like=like)
        t = draw(rng, "uniform", (*shape, cls.space_dim), dtype if dtype is not None else rot.dtype, like)
        return cls.from_rotation_translation(rot, t)

    # ---- kernels
    @classmethod
    def _k_compose(cls, xp: Any, a: Comps, b: Comps) -> Comps:
        ra, ta = cls._split(a)
        rb, tb = cls._split(b)
        r = cls.Rot._k_compose(xp, ra, rb)
        t = cls.Rot._k_apply(xp, ra, tb)
        return [*r, *(ti + tai for ti, tai in zip(t, ta))]

    @classmethod
    def _k_inverse(cls, xp: Any, a: Comps) -> Comps:
        ra, ta = cls._split(a)
        ri = cls.Rot._k_inverse(xp, ra)
        t = cls.Rot._k_apply(xp, ri, ta)
        return [*ri, *(-ti for ti in t)]

    @classmethod
    def _k_apply(cls, xp: Any, a: Comps, p: Comps) -> Comps:
        ra, ta = cls._split(a)
        q = cls.Rot._k_apply(xp, ra, p)
        return [qi + ti for qi, ti in zip(q, ta)]

    @classmethod
    def _k_exp(cls, xp: Any, tangent: Comps) -> Comps:
        n = cls.space_dim
        r, t = cls.Rot._k_exp_V(xp, tangent[n:], tangent[:n])
        return [*r, *t]

    @classmethod
    def _k_log(cls, xp: Any, a: Comps) -> Comps:
        ra, ta = cls._split(a)
        omega, v = cls.Rot._k_log_Vinv(xp, ra, ta)
        return [*v, *omega]

    @classmethod
    def _k_affine_rows(cls, xp: Any, a: Comps) -> list[list[Array]]:
        ra, ta = cls._split(a)
        rows = cls.Rot._k_affine_rows(xp, ra)
        return [[*row, ti] for row, ti in zip(rows, ta)]

    @classmethod
    def _k_normalize(cls, xp: Any, a: Comps) -> Comps:
        ra, ta = cls._split(a)
        return [*cls.Rot._k_normalize(xp, ra), *ta]
