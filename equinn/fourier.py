"""The block-diagonal product in the group's Fourier basis, for maps out of regular fields.

In the real Fourier basis Q of :func:`groups.fourier_basis`, an equivariant map from F_in regular
fields to F_out regular fields and any irreps splits into one small product per irrep ψ (Schur):

- ψ absolutely irreducible (dimension d, m = d copies in ρ_r): the same (m·F_in × m·F_out) matrix
  for each of ψ's d coordinates — d products of N rows;
- ψ of complex type (C_n's 2-D irreps, m = 1): one (2·F_in × 2·F_out) product of N rows;

and an output irrep of type ψ is extra columns of ψ's product. So the map costs Σ_ψ d·m²
(or 4) multiply-adds per field pair instead of |G|² — 1/|G| of the dense product for the
one-dimensional irreps of C_2, D_1, D_2 — plus the transforms u = Q x of the input fields and
y = Qᵀ v of the output fields (memory-bound: sums of the coordinates' strided views for groups of
order ≤ 4 in float32 and float64 — for order 4 through a butterfly's shared pair sums — one small
product per field otherwise). Whether that pays depends on the
machine, the precision and the batch: :func:`takes_fourier` measures it once per layer shape, batch
and precision, cached on disk.

The blocks are linear in the layer's coefficients: each type pair's coefficients w[o, i, k] map to
ψ's block through a small fixed M_ψ (Q B_k Qᵀ restricted to ψ, B_k the intertwiner basis), so a
training forward builds them with one small product per type pair — 1/|G| of the dense weight's
entries — and never expands the dense W (which would then cost two transforms of its own).

Both forms compute the same map; in floating point they differ by rounding (tests/test_linear.py
compares them to 1e-12 in float64, gradients included).
"""
from __future__ import annotations

import json
import os
import platform
import statistics
import time
from pathlib import Path

import numpy as np
import torch

from groups import Representation, fourier_basis, irrep_type

from .expansion import BlockExpansion


class FourierProduct:
    """x ↦ W x for W ∈ Hom_G(regular^F_in, ρ_out), run block-diagonally (module docstring), with
    the blocks computed from the layer's coefficients (``expansion``'s) and never from the dense W."""

    def __init__(self, expansion: BlockExpansion):
        rho_in, rho_out = expansion.rho_in, expansion.rho_out
        if not FourierProduct.applies(rho_in, rho_out):
            raise ValueError(f"no Fourier-basis product for {rho_in} → {rho_out}")
        group = rho_in.group
        self.n = n = group.order
        self.f_in = rho_in.dim // n
        q, blocks = fourier_basis(group)
        coordinates: dict[Representation, list[np.ndarray]] = {}  # the output's components by type
        for c, o in zip(rho_out.components, rho_out.offsets):
            coordinates.setdefault(c, []).append(np.arange(o, o + c.dim))
        fields = coordinates.pop(group.regular, [])
        self.f_out = len(fields)
        irreps = {b.irrep: [] for b in blocks}  # ψ → its output types, in the coefficients' order
        for t in coordinates:
            irreps[irrep_type(t)].append(t)
        # the irreps whose Fourier coordinates some output reads, where they sit in u = Q_in x, and
        # the coordinates of the output irreps of their type
        self.read, start = [], 0
        for b in blocks:
            if self.f_out or irreps[b.irrep]:
                self.read.append((b, start, [rows for t in irreps[b.irrep] for rows in coordinates[t]]))
                start += b.stop - b.start
        self.q = q
        self.q_in = np.concatenate([q[b.start:b.stop] for b, _, _ in self.read])
        # For the elementwise transforms, row r of Q is fold[r] times a row of signs where its entries
        # share one magnitude; fold moves into the blocks, so the transforms are sums without a scale.
        self.fold = np.ones(self.n)
        for b in blocks:
            span = 2 if b.complex_type else b.copies  # the rows one block multiplies: ψ's first coordinate
            magnitudes = [np.abs(q[r])[q[r] != 0] for r in range(b.start, b.stop)]
            uniform = [np.allclose(m, m[0]) for m in magnitudes]
            tops = np.array([m[0] for m in magnitudes]).reshape(-1, span)  # (ψ's coordinates, span)
            if all(uniform) and np.allclose(tops, tops[0]):  # the same fold for each coordinate's block
                self.fold[b.start:b.stop] = tops.reshape(-1)
        self.signs = _SignSums(q / self.fold[:, None])
        rows_in = [self.signs.matrix[b.start:b.stop] for b, _, _ in self.read]
        self.signs_in = _SignSums(np.concatenate(rows_in))
        order = [np.concatenate(fields) if fields else np.zeros(0, dtype=np.int64)]
        order += [rows[k:k + 1] for b, _, comps in self.read for rows in comps for k in range(b.dim)]
        order = np.concatenate(order)
        self.layout = None if np.array_equal(order, np.arange(rho_out.dim)) else np.argsort(order)
        self.maps = [self._coefficient_maps(expansion, b, irreps[b.irrep]) for b, _, _ in self.read]
        self.signature = f"{group}:{rho_in.dim}->{rho_out}"
        self._cast: dict = {}

    def _coefficient_maps(self, expansion: BlockExpansion, b, types) -> list[tuple]:
        """How ψ's block reads the coefficients: per output type (regular first, then the irrep types
        of ψ), its (offset, copies, M, M folded) with block entries Σ_k w[o, i, k] M[k, c, e] at row
        (c, i) — u coordinate c of input field i — and column e of output copy o; M in float64, and
        M folded with ``fold`` moved in (rows by their u coordinate's, regular columns by their v
        coordinate's)."""
        regular = expansion.rho_in.group.regular
        span = 2 if b.complex_type else b.copies
        fold = self.fold[b.start:b.start + span]
        maps = []
        for t in ([regular] if self.f_out else []) + types:
            offset, copies, _, _, basis = expansion.pair(t, regular)
            # Q B_k Qᵀ (regular) or B_k Qᵀ (an irrep): ψ's part is the Fourier coordinates' map
            image = np.einsum("pa,kab,ub->kpu", self.q, basis, self.q) if t == regular else basis @ self.q.T
            p = b.start if t == regular else 0
            cols = span if t == regular else (2 if b.complex_type else 1)
            m = image[:, p:p + cols, b.start:b.start + span].transpose(0, 2, 1)  # (K, c, e)
            folded = m * fold[None, :, None] * (fold[None, None, :cols] if t == regular else 1.0)
            maps.append((offset, copies, m, folded))
        return maps

    @staticmethod
    def applies(rho_in: Representation, rho_out: Representation) -> bool:
        """ρ_in is regular fields, ρ_out regular fields and irreps (in the irreps' own bases)."""
        group = rho_in.group
        return (group.order > 1 and all(c == group.regular for c in rho_in.components)
                and all(c == group.regular or irrep_type(c) is not None for c in rho_out.components))

    def _constants(self, like: torch.Tensor):
        key = (like.device, like.dtype)
        if key not in self._cast:
            layout = None if self.layout is None else torch.as_tensor(self.layout, device=like.device)
            self._cast[key] = (torch.tensor(self.q, dtype=like.dtype, device=like.device),
                               torch.tensor(self.q_in, dtype=like.dtype, device=like.device), layout)
        return self._cast[key]

    def _maps(self, like: torch.Tensor, folded: bool) -> list[list[tuple[int, int, torch.Tensor]]]:
        key = ("maps", like.device, like.dtype, folded)
        if key not in self._cast:
            self._cast[key] = [[(offset, copies, torch.tensor(f if folded else m, dtype=like.dtype,
                                                                device=like.device))
                                for offset, copies, m, f in maps] for maps in self.maps]
        return self._cast[key]

    def elementwise(self, dtype: torch.dtype) -> bool:
        """Whether the transforms run as sums of coordinate views (:data:`ELEMENTWISE_ORDER`)."""
        return self.n <= ELEMENTWISE_ORDER and dtype in (torch.float32, torch.float64)

    def blocks(self, coefficients: torch.Tensor, folded: bool = False) -> list[torch.Tensor]:
        """One matrix per irrep ψ read, (K_ψ, O_ψ), from the layer's coefficients: rows (c, i),
        columns [(c′, o) regular fields…, irreps…] (absolutely irreducible ψ; the same matrix for
        each of ψ's coordinates) or (coordinate, [regular fields…, irreps…]) (complex type); ``folded``:
        with the transforms' scales moved in, for the elementwise transforms. A few small products —
        1/|G| of the dense weight's entries — where deriving them from the dense W would first
        expand it and then transform both of its sides."""
        out = []
        for (b, _, _), maps in zip(self.read, self._maps(coefficients, folded)):
            parts = []
            for offset, copies, m in maps:
                k = m.shape[0]
                w = coefficients[offset:offset + copies * self.f_in * k].view(copies, self.f_in, k)
                parts.append(torch.einsum("oik,kce->cieo", w, m))  # (span, F_in, e, copies)
            if b.complex_type:
                block = (parts[0] if len(parts) == 1 else torch.cat(parts, -1)).reshape(2 * self.f_in, -1)
            else:
                parts = [part.reshape(b.copies * self.f_in, -1) for part in parts]
                block = parts[0] if len(parts) == 1 else torch.cat(parts, -1)
            out.append(block)
        return out

    def apply(self, x: torch.Tensor, blocks: list[torch.Tensor], bias: torch.Tensor | None) -> torch.Tensor:
        q, q_in, layout = self._constants(x)
        rows = x.shape[:-1]
        fields = x.reshape(-1, self.f_in, self.n)
        n_rows = fields.shape[0]
        elementwise = self.elementwise(x.dtype)
        if elementwise:  # u_k = Σ_a signs[k, a] x_a on the coordinates' strided views (blocks folded)
            u_rows = _Analysis.apply(fields, self.signs_in)

            def u(start: int, stop: int) -> torch.Tensor:  # (N, (stop − start)·F_in)
                return u_rows[start] if stop - start == 1 else torch.cat(u_rows[start:stop], 1)
        else:
            u_all = (fields @ q_in.T).transpose(1, 2).contiguous()  # (N, u, F_in)

            def u(start: int, stop: int) -> torch.Tensor:
                return u_all[:, start:stop].reshape(n_rows, -1)
        fourier, irreps = [], []  # v's coordinates in Q's order, (N, F_out) each; the irrep outputs
        for (b, us, comps), block in zip(self.read, blocks):
            m = b.copies
            # the irreps of type ψ are the last columns of ψ's product; each comes out as its d coordinates
            if b.complex_type:
                v = (u(us, us + 2) @ block).view(n_rows, 2, -1)
                fourier += v[:, :, : self.f_out].unbind(1)
                if comps:
                    irreps.append(v[:, :, self.f_out:].transpose(1, 2).flatten(1))
            else:
                vs = [u(us + k * m, us + (k + 1) * m) @ block for k in range(b.dim)]
                for v in vs:  # one copy (sign irreps): v itself, without an unbind
                    head = v[:, :m * self.f_out]
                    fourier += [head] if m == 1 else head.view(n_rows, m, self.f_out).unbind(1)
                if comps:
                    irreps.append(vs[0][:, m * self.f_out:] if b.dim == 1 else
                                  torch.stack([v[:, m * self.f_out:] for v in vs], -1).flatten(1))
        parts = []
        if self.f_out:  # y = Qᵀ v per field
            if elementwise:
                parts.append(_Synthesis.apply(self.signs, *fourier).flatten(1))
            else:
                parts.append((torch.stack(fourier, 2) @ q).reshape(n_rows, -1))
        parts += irreps
        y = parts[0] if len(parts) == 1 else torch.cat(parts, 1)
        if layout is not None:
            y = y[:, layout]
        y = y.reshape(*rows, y.shape[-1])
        return y if bias is None else y + bias


# Up to this group order the transforms run as sums of the coordinates' views (|G|² elementwise
# terms at most); above it as one small product per field, which is cheaper than |G|² passes. bf16
# takes the small product at every order: it accumulates in float32 and rounds once, where each
# partial sum of the views would round.
ELEMENTWISE_ORDER = 4


class _SignSums:
    """The sums a transform with coefficient matrix S makes, planned once: by row, u_k = Σ_a S[k, a]
    x_a (the analysis), and by column, y_a = Σ_k S[k, a] v_k (the synthesis, and the analysis's
    backward) — each as the pair sums it shares (:func:`_plan`) and (coefficient, index) terms
    without the zeros, unit coefficients first. ``pairings=()`` sums every output straight from the
    coordinates."""

    def __init__(self, matrix: np.ndarray, pairings=None):
        self.matrix = matrix
        self.row_pairs, self.rows = _plan(matrix, pairings)
        self.column_pairs, self.columns = _plan(matrix.T, pairings)


Plan = tuple[tuple[tuple[int, int, float], ...], list[tuple[tuple[float, int], ...]]]
PAIRINGS = (((0, 1), (2, 3)), ((0, 2), (1, 3)), ((0, 3), (1, 2)))  # of four inputs


def _plan(matrix: np.ndarray, pairings=None) -> Plan:
    """Output k = Σ_a matrix[k, a] x_a in as few passes over the data as we find: each output
    directly from the inputs, or — for four inputs — from the first stage of a butterfly, pair sums
    p = x_i + s x_j (s = ±1) that two outputs or more share: 8 passes instead of 12 for D_2's
    transforms, 6 instead of 8 for C_4's. The pairs (i, j, s) become inputs n, n + 1, … of the
    outputs' (coefficient, input) terms. ``pairings`` (default: :data:`PAIRINGS` for four inputs,
    none otherwise) are the butterflies tried; ``()`` gives the direct plan."""
    best: Plan = ((), [_terms(row) for row in matrix])
    if pairings is None:
        pairings = PAIRINGS if matrix.shape[1] == 4 else ()
    for pairing in pairings:
        planned = _paired(matrix, pairing)
        if planned is not None and _passes(planned) < _passes(best):
            best = planned
    return best


def _paired(matrix: np.ndarray, pairing) -> Plan | None:
    """The outputs through the pair sums of ``pairing``; None where an output weighs a pair's two
    inputs by different magnitudes (no shared sum then)."""
    n = matrix.shape[1]
    pairs, rows = [], []
    for row in matrix:
        terms = []
        for i, j in pairing:
            a, b = float(row[i]), float(row[j])
            if a and b:
                if abs(a) != abs(b):
                    return None
                pair = (i, j, b / a)
                pairs += [pair] if pair not in pairs else []
                terms.append((a, pair))
            elif a or b:
                terms.append((a or b, i if a else j))
        rows.append(terms)
    shared = [pair for pair in pairs if sum(t == pair for terms in rows for _, t in terms) > 1]
    index = {pair: n + k for k, pair in enumerate(shared)}

    def resolved(terms):  # a pair sum only one output reads saves nothing: it adds both inputs itself
        out = []
        for c, t in terms:
            if isinstance(t, int):
                out.append((c, t))
            elif t in index:
                out.append((c, index[t]))
            else:
                out += [(c, t[0]), (c * t[2], t[1])]
        return tuple(sorted(out, key=lambda term: term[0] != 1))

    return tuple(shared), [resolved(terms) for terms in rows]


def _passes(plan: Plan) -> int:
    """Passes over the data: one per pair sum, and per output one per added term (at least one)."""
    pairs, outputs = plan
    return len(pairs) + sum(max(1, len(terms) - 1) for terms in outputs)


def _terms(coefficients: np.ndarray) -> tuple[tuple[float, int], ...]:
    terms = [(float(c), i) for i, c in enumerate(coefficients) if c != 0]
    return tuple(sorted(terms, key=lambda t: t[0] != 1))


def _combine_into(out: torch.Tensor | None, parts, terms) -> torch.Tensor:
    """out = Σ c · parts[i] over the (c, i) terms, in fused passes (a · x + b · y is one); a new
    tensor for ``out=None``. ``out`` may be a strided view — the transforms write the coordinates of
    regular fields in place — so the partial sums stay contiguous and only the last pass writes it."""
    (c0, i0), rest = terms[0], terms[1:]
    if not rest:
        return torch.mul(parts[i0], c0, out=out)
    *middle, (c_last, i_last) = rest
    total = parts[i0] if c0 == 1 else parts[i0] * c0
    if middle:
        total = torch.add(total, parts[middle[0][1]], alpha=middle[0][0])
        for c, i in middle[1:]:
            total.add_(parts[i], alpha=c)
    return torch.add(total, parts[i_last], alpha=c_last, out=out)


def _with_pairs(parts, pairs) -> list:
    return [*parts, *(torch.add(parts[i], parts[j], alpha=s) for i, j, s in pairs)]


def _synthesize(parts, sums: _SignSums) -> torch.Tensor:
    """(N, F, n) with [..., a] = Σ_k S[k, a] parts[k], parts (N, F) each."""
    parts = _with_pairs(parts, sums.column_pairs)
    if torch.compiler.is_compiling():  # dynamo traces no strided out=, and inductor fuses the stack
        return torch.stack([_combine_into(None, parts, terms) for terms in sums.columns], -1)
    y = parts[0].new_empty(*parts[0].shape, len(sums.columns))
    for a, terms in enumerate(sums.columns):
        _combine_into(y[..., a], parts, terms)
    return y


def _analyse(fields: torch.Tensor, sums: _SignSums) -> tuple[torch.Tensor, ...]:
    """u_k = Σ_a S[k, a] fields[..., a] for each row k of S, (N, F) each."""
    xs = _with_pairs(fields.unbind(-1), sums.row_pairs)
    return tuple(_combine_into(None, xs, terms) for terms in sums.rows)


class _Analysis(torch.autograd.Function):
    """The transform into Fourier coordinates; its backward is the synthesis with the same signs, so
    the input gradient is written field by field in place, not stacked."""

    @staticmethod
    def forward(ctx, fields, signs):
        ctx.signs = signs
        return _analyse(fields, signs)

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, *grads):
        return _synthesize(grads, ctx.signs), None


class _Synthesis(torch.autograd.Function):
    """The transform back to regular fields (N, F, n); its backward is the analysis."""

    @staticmethod
    def forward(ctx, signs, *parts):
        ctx.signs = signs
        return _synthesize(parts, signs)

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad):
        return None, *_analyse(grad, ctx.signs)


# -- when the Fourier product pays -----------------------------------------------------------------
# Below this many rows (acting, a few environments at a time) the dense product is always taken,
# and its floats are those of ``export()``. From here up the measurement decides: at the world
# model's batch of 16, where a step reads the whole weight for a few rows, the blocks' 1/|G| of
# its entries can pay (D_2), or the transforms' extra passes cost more (D_1).
MIN_ROWS = 16
MODES = ("auto", "always", "never")
_mode = "auto"


def set_block_product(mode: str) -> str:
    """Where layers out of regular fields take the Fourier product for batches of ≥ ``MIN_ROWS``
    rows: ``auto`` (where it measured faster on this machine), ``always`` or ``never``.
    Returns the previous mode."""
    global _mode
    if mode not in MODES:
        raise ValueError(f"block product mode must be one of {', '.join(MODES)}, got {mode!r}")
    previous, _mode = _mode, mode
    return previous


def takes_fourier(layer, x: torch.Tensor, dtype: torch.dtype) -> bool:
    """Whether ``layer`` (an EquivariantLinear with a ``fourier`` product) runs ``x`` (in ``dtype``)
    block-diagonally."""
    rows = x.numel() // max(x.shape[-1], 1)
    if _mode == "never" or rows < MIN_ROWS:
        return False
    if _mode == "always":
        return True
    backward = torch.is_grad_enabled() and (x.requires_grad or layer.coefficients.requires_grad)
    sequence = layer.__dict__.get("_shared") is not None  # in expand_once: one expansion for every step
    bucket = min(1 << (rows.bit_length() - 1), MEASURE_ROWS)
    key = (layer.fourier.signature, bucket, dtype, x.device.type, backward, sequence)
    choice = _choices.known.get(key)
    if choice is None:
        choice = _choices.get(key, lambda: _measure(layer, bucket, dtype, x.device, backward, sequence))
    return choice


MEASURE_ROWS = 16384  # larger batches are decided by this size's measurement (both costs scale with rows)


def _measure(layer, rows: int, dtype, device, backward: bool, sequence: bool) -> bool:
    """Time both products of this layer on random rows; the Fourier one is taken only where it is
    faster by 5 % in two separate sets of timings (:func:`_fourier_faster`): a wrong Fourier choice
    is kept for good and can cost 2× (on one CPU a single set of 5 pairs chose it for a layer whose
    Fourier product then ran at twice the dense one's time), so one noisy set must not decide. For
    training (``backward``) each time includes the backward pass, and — outside a ``sequence``
    (``expand_once``), where one expansion serves every step — the expansion from the coefficients
    (the dense weight or the blocks), which a training forward then does each time."""
    def timer(f):
        def run():
            if device.type == "cuda":
                torch.cuda.synchronize(device)
            start = time.perf_counter()
            y = f()
            if backward:
                y.backward(torch.ones_like(y))
            if device.type == "cuda":
                torch.cuda.synchronize(device)
            return time.perf_counter() - start
        return run

    product, expansion = layer.fourier, layer.weight_expansion
    # a forked generator: a run measuring here draws the same training noise as one that reads the cache
    devices = [device] if device.type == "cuda" else []
    with torch.random.fork_rng(devices=devices), torch.autocast(device.type, enabled=False), \
            torch.set_grad_enabled(backward):
        x = torch.randn(rows, expansion.rho_in.dim, device=device, dtype=dtype, requires_grad=backward)
        c = layer.coefficients.detach().clone().requires_grad_(backward)
        folded = product.elementwise(dtype)

        def weight():
            return expansion(c).to(dtype)

        def blocks():
            return [b.to(dtype) for b in product.blocks(c, folded)]

        if not backward or sequence:  # expanded once: from the eval cache, or once per sequence
            with torch.no_grad():
                fixed_weight = weight().requires_grad_(backward)
                fixed_blocks = [b.requires_grad_(backward) for b in blocks()]
            weight, blocks = (lambda: fixed_weight), (lambda: fixed_blocks)
        dense = timer(lambda: torch.nn.functional.linear(x, weight()))
        fourier = timer(lambda: product.apply(x, blocks(), None))
        dense(), fourier()  # warm-up
        return _fourier_faster(dense, fourier)


def _fourier_faster(dense, fourier, pairs: int = 5) -> bool:
    """Whether the Fourier product's median time is below 95 % of the dense one's in each of two
    separate sets of ``pairs`` timings (each timer returns one time), pairs run in alternating order."""
    def one_set() -> bool:
        times = []
        for i in range(pairs):
            if i % 2:
                f = fourier()
                times.append((dense(), f))
            else:
                times.append((dense(), fourier()))
        return statistics.median(t[1] for t in times) < 0.95 * statistics.median(t[0] for t in times)

    return one_set() and one_set()


# Part of the cache key: raised whenever the Fourier product's implementation changes, since the
# timings that chose between it and the dense product then no longer hold.
PRODUCT_VERSION = 5


class _Choices:
    """Measured choices, kept for the process and on disk per machine (CPU model, threads, torch
    version): a machine decides each layer shape once, so reruns of a seed take the same path."""

    def __init__(self):
        self._memory: dict[str, bool] | None = None  # as stored: "signature|rows=…|dtype|device|mode"
        self.known: dict[tuple, bool] = {}  # this process's lookups by key tuple, for the per-call lookup
        self.used: dict[str, bool] = {}  # the same by stored name

    @staticmethod
    def _path():
        return Path(os.environ.get("EQUINN_CACHE", Path.home() / ".cache" / "equinn")) / "block_product.json"

    @staticmethod
    def _machine() -> str:
        cpu = platform.processor() or "cpu"
        try:
            with open("/proc/cpuinfo") as f:
                cpu = next(
                    (line.split(":", 1)[1].strip() for line in f if line.startswith("model name")), cpu
                )
        except OSError:
            pass
        return f"{cpu}|threads={torch.get_num_threads()}|torch {torch.__version__}|product {PRODUCT_VERSION}"

    def _load(self) -> dict:
        try:
            stored = json.loads(self._path().read_text())
        except (OSError, ValueError):
            stored = {}
        return stored if isinstance(stored, dict) else {}

    def get(self, key: tuple, measure) -> bool:
        signature, rows, dtype, device, backward, sequence = key
        name = (
            f"{signature}|rows={rows}|{str(dtype).removeprefix('torch.')}|{device}"
            f"|{'train' if backward else 'forward'}{'|sequence' if sequence else ''}"
        )
        self.known[key] = self.used[name] = self._lookup(name, measure)
        return self.known[key]

    def _lookup(self, key: str, measure) -> bool:
        machine = self._machine()
        if self._memory is None:
            self._memory = {k: v for k, v in self._load().get(machine, {}).items() if isinstance(v, bool)}
        if key not in self._memory:
            self._memory[key] = bool(measure())
            path = self._path()
            try:  # merged with what other processes stored meanwhile, then replaced atomically
                stored = self._load()
                stored.setdefault(machine, {}).update(self._memory)
                path.parent.mkdir(parents=True, exist_ok=True)
                tmp = path.with_suffix(f".{os.getpid()}.tmp")
                tmp.write_text(json.dumps(stored, indent=1, sort_keys=True))
                os.replace(tmp, path)
            except OSError:
                pass  # a read-only home: the choice holds for this process only
        return self._memory[key]


_choices = _Choices()


def block_product_choices() -> dict[str, bool]:
    """The choices this process's layers have taken, measured or read from the cache (layer shape,
    rows, dtype, device, mode and whether in a sequence → Fourier?) — not the cache's other entries."""
    return dict(_choices.used)
