"""From basis coefficients to dense weights, once per forward — or once per sequence.

Equivariant layers keep as parameters the coefficients of their weight in the intertwiner basis
(escnn's design) and *expand* them into a dense matrix that plain BLAS kernels then use,
so a layer costs what a dense layer of the same shape costs plus one small expansion.

:class:`BlockExpansion` does the expansion. The components of ρ_in and ρ_out are grouped by type;
every (out type, in type) pair contributes one block ``Σ_k w[o, i, k] B_k`` for all copies at
once (one small matmul), and the blocks are placed back in the representation's own layout.

:class:`Expandable` is the base of every layer with expanded weights. It decides when to expand:
- training: on every forward, so gradients reach the coefficients;
- eval with no gradient needed: once, cached until a parameter changes — in place (its version
  counter moves) or replaced. A write through ``p.data`` bypasses the version counter and is not
  seen: call :func:`refresh` on the module after such edits;
- inside ``with expand_once(model):``: once for the whole block, autograd graph kept, so a time
  loop (the RSSM, the GRU) reuses one expansion for all steps and backward still works.

Precision: the expansion always runs in the parameters' own dtype (float32 master weights, float64
in the exactness tests), with autocast off, so an equivariant weight is exactly the intertwiner it
stands for. Under ``torch.autocast`` a layer computes in autocast's dtype (bfloat16, float16) with a
copy of the expansion cast once per expansion — once per sequence under ``expand_once`` — rather
than once per call as autocast would cast a weight that is not a leaf parameter.
"""
from __future__ import annotations

import contextlib
from collections import OrderedDict

import numpy as np
import torch
from torch import nn

from groups import Representation, check_same_group, component_basis


class BlockExpansion:
    """The linear map coefficients (n_coefficients,) → W (ρ_out.dim, ρ_in.dim) onto Hom_G(ρ_in, ρ_out)."""

    def __init__(self, rho_in: Representation, rho_out: Representation):
        check_same_group(rho_in, rho_out)
        self.rho_in, self.rho_out = rho_in, rho_out
        in_types, in_perm = _group_by_type(rho_in)
        out_types, out_perm = _group_by_type(rho_out)
        # blocks[r][c] = (coefficient offset, m_out, m_in, K, float64 basis), None where Hom is 0.
        self.blocks = []
        self._out_types, self._in_types = out_types, in_types
        offset, std = 0, []
        for t_out, m_out in out_types.items():
            row = []
            for t_in, m_in in in_types.items():
                basis = component_basis(t_in, t_out)
                row.append(None if len(basis) == 0 else (offset, m_out, m_in, len(basis), basis))
                offset += m_out * m_in * len(basis)
            self.blocks.append(row)
            # LeCun-normal in the basis: E‖W x‖² = t_out.dim per output component for unit-variance
            # x, since E‖Σ_k w_k B_k x‖² = σ² Σ_k ‖B_k‖²_F over all input copies.
            fan = sum(r[2] * float(np.sum(r[4] ** 2)) for r in row if r is not None)
            for r in row:
                if r is not None:
                    std.append(np.full(r[1] * r[2] * r[3], np.sqrt(t_out.dim / fan)))
        self.n_coefficients = offset
        self.init_std = np.concatenate(std) if std else np.zeros(0)
        self._out_inverse = None if out_perm is None else np.argsort(out_perm)
        self._in_inverse = None if in_perm is None else np.argsort(in_perm)
        self._cast_cache: dict = {}

    def pair(self, t_out: Representation, t_in: Representation):
        """Where the (t_out, t_in) type pair's coefficients sit: (offset, m_out, m_in, K, basis
        (K, t_out.dim, t_in.dim) in float64), read as ``coefficients[offset:offset + m_out·m_in·K]
        .view(m_out, m_in, K)`` over the copies of each type in order of appearance; None where
        Hom_G(t_in, t_out) = 0."""
        return self.blocks[list(self._out_types).index(t_out)][list(self._in_types).index(t_in)]

    def _bases(self, like: torch.Tensor):
        key = (like.device, like.dtype)
        if key not in self._cast_cache:
            # Cast from the float64 master copy, so float64 layers are exact whatever came before.
            bases = [
                [
                    None if r is None else torch.tensor(r[4], dtype=like.dtype, device=like.device).flatten(1)
                    for r in row
                ]
                for row in self.blocks
            ]
            perms = tuple(
                None if p is None else torch.as_tensor(p, device=like.device)
                for p in (self._out_inverse, self._in_inverse)
            )
            self._cast_cache[key] = (bases, perms)
        return self._cast_cache[key]

    def __call__(self, coefficients: torch.Tensor) -> torch.Tensor:
        bases, (out_inv, in_inv) = self._bases(coefficients)
        rows = []
        for (t_out, m_out), row, row_bases in zip(self._out_types.items(), self.blocks, bases):
            blocks = []
            for (t_in, m_in), r, basis in zip(self._in_types.items(), row, row_bases):
                if r is None:
                    blocks.append(coefficients.new_zeros(m_out * t_out.dim, m_in * t_in.dim))
                    continue
                o, _, _, k, _ = r
                w = coefficients[o : o + m_out * m_in * k].view(m_out * m_in, k)
                # (o i, k) @ (k, a b) → (o, i, a, b) → (o a, i b)
                block = (w @ basis).view(m_out, m_in, t_out.dim, t_in.dim).transpose(1, 2)
                blocks.append(block.reshape(m_out * t_out.dim, m_in * t_in.dim))
            rows.append(blocks[0] if len(blocks) == 1 else torch.cat(blocks, dim=1))
        weight = rows[0] if len(rows) == 1 else torch.cat(rows, dim=0)
        if out_inv is not None:
            weight = weight[out_inv]
        if in_inv is not None:
            weight = weight[:, in_inv]
        # Contiguous, so F.linear takes the same kernel as for an exported nn.Linear (identical floats).
        return weight.contiguous()


def _group_by_type(rho: Representation):
    """Component types in order of first appearance with their counts, and the coordinate order
    that puts copies of each type next to each other (None when it already is the layout)."""
    types: OrderedDict[Representation, int] = OrderedDict()
    coords: dict[Representation, list[np.ndarray]] = {}
    for c, o in zip(rho.components, rho.offsets):
        types[c] = types.get(c, 0) + 1
        coords.setdefault(c, []).append(np.arange(o, o + c.dim))
    perm = np.concatenate([np.concatenate(coords[t]) for t in types])
    return types, (None if np.array_equal(perm, np.arange(rho.dim)) else perm)


class Expandable(nn.Module):
    """A module whose forward uses tensors expanded from its own parameters (see module docstring).

    ``_expand()`` gives the dense tensors; a layer may offer other forms of the same expansion
    (``_expand_form(form)``, e.g. the Fourier-basis blocks of :class:`~equinn.EquivariantLinear`),
    each cached and shared by the same rules.
    """

    def _expand(self) -> tuple[torch.Tensor | None, ...]:
        raise NotImplementedError

    def _expand_form(self, form) -> tuple[torch.Tensor | None, ...]:
        raise ValueError(f"{type(self).__name__} has no expansion form {form!r}")

    def _expand_exact(self, form=None) -> tuple[torch.Tensor | None, ...]:
        device = next(self.parameters(recurse=False)).device.type
        with torch.autocast(device, enabled=False):
            return self._expand() if form is None else self._expand_form(form)

    def expanded(self, dtype: torch.dtype | None = None, form=None) -> tuple[torch.Tensor | None, ...]:
        """The expanded tensors (``form``: None for the dense ones) in the parameters' dtype, or cast
        to ``dtype`` (once per expansion)."""
        shared = self.__dict__.get("_shared")
        if shared is not None and form in shared:  # inside expand_once, after the block's first call
            tensors = shared[form]
        else:
            params = list(self.parameters(recurse=False))
            needs_grad = torch.is_grad_enabled() and any(p.requires_grad for p in params)
            if self.training or needs_grad:
                tensors = self._expand_exact(form)
            else:
                key = tuple((p.data_ptr(), p._version, p.dtype, p.device) for p in params)
                caches = self.__dict__.setdefault("_eval_cache", {})
                cache = caches.get(form)
                if cache is None or cache[0] != key:
                    with torch.no_grad():
                        cache = caches[form] = (key, self._expand_exact(form))
                tensors = cache[1]
            if shared is not None:
                shared[form] = tensors
        if dtype is None or all(t is None or t.dtype == dtype for t in tensors):
            return tensors
        cast_key = ("cast", dtype, form)
        if shared is not None and cast_key in shared:  # a plain lookup, which a compiled step can trace
            return shared[cast_key]
        cast = self.derived(cast_key, tensors,
                            lambda: tuple(None if t is None else t.to(dtype) for t in tensors))
        if shared is not None:
            shared[cast_key] = cast
        return cast

    def refresh(self) -> None:
        """Forget the cached expansion and everything derived from it (see the module docstring)."""
        self.__dict__.pop("_eval_cache", None)
        self.__dict__.pop("_derived", None)

    def derived(self, key, source, compute):
        """``compute()``, memoised for as long as ``source`` (an expansion) is the current one."""
        memo = self.__dict__.setdefault("_derived", {})
        hit = memo.get(key)
        if hit is None or hit[0] is not source:  # the memo holds ``source``, so its id cannot be reused
            hit = memo[key] = (source, compute())
        return hit[1]


def compute_dtype(x: torch.Tensor) -> torch.dtype:
    """The dtype an equivariant layer computes in for input ``x``: autocast's where autocast is on
    for x's device and would cast x (float32 or already its dtype), else x's own."""
    device = x.device.type
    if torch.is_autocast_enabled(device):
        low = torch.get_autocast_dtype(device)
        if x.dtype in (torch.float32, low):
            return low
    return x.dtype


def refresh(module: nn.Module) -> nn.Module:
    """Drop the eval-mode weight caches of every equivariant layer in ``module``, e.g. after
    editing parameters through ``.data`` (which the caches cannot see)."""
    for m in module.modules():
        if isinstance(m, Expandable):
            m.refresh()
    return module


@contextlib.contextmanager
def expand_once(module: nn.Module):
    """Within the block, every equivariant layer of ``module`` expands its weights at most once.

    Use it around a time loop: ``with expand_once(rssm): for t in range(T): ...``. The expanded
    weights stay in the autograd graph, so ``loss.backward()`` after the block is correct. Do not
    step an optimiser inside the block (the expansion would be stale).
    """
    layers = [m for m in module.modules() if isinstance(m, Expandable)]
    previous = [m.__dict__.get("_shared") for m in layers]
    for m, p in zip(layers, previous):
        if p is None:
            m.__dict__["_shared"] = {}
    try:
        yield module
    finally:
        for m, p in zip(layers, previous):
            m.__dict__["_shared"] = p
