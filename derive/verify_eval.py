"""The verification's evaluator: the expressions of :class:`~vsgen.derive.sampling.Evaluator`,
evaluated at many states at once and without building a SymEngine ``Lambdify`` for the large
identity sides.

Building a ``Lambdify`` of an identity side costs far more than evaluating it at the 50
states of a check (most of ``vsgen verify`` went into it). :meth:`FastEvaluator.many` instead
compiles the expressions' SymEngine text, which is Python syntax for the polynomials and
rational functions the identities are made of, into one Python function of the symbols, and
calls it once on numpy arrays holding every state (elementwise IEEE arithmetic: the same
values up to round-off). The text is exact only for integers and rationals, so an expression
with a floating-point constant or a function Python does not have here falls back to
``Lambdify``, as does an evaluation that raises.
"""
from __future__ import annotations

import keyword
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from .model import Model
from .sampling import Evaluator

__all__ = ["FastEvaluator"]

_FALLBACK = (RecursionError, SyntaxError, MemoryError, ValueError, OverflowError)


class FastEvaluator(Evaluator):
    """:class:`Evaluator` plus :meth:`many` (vectorised over states) and a gathered
    :meth:`vector`; single-state calls keep the cached ``Lambdify``."""

    def __init__(self, model: Model):
        super().__init__(model)
        names = self.names
        self._args = (", ".join(names) if len(set(names)) == len(names)
                      and all(n.isidentifier() and not keyword.iskeyword(n) for n in names)
                      else None)
        self._compiled: dict[int, tuple[object, Callable[..., Any] | None]] = {}
        gather: dict[str, tuple[list[int], list[tuple[int, ...]]]] = {}
        for i, name in enumerate(names):
            inp, idx = self.table[name]
            gather.setdefault(inp, ([], []))
            gather[inp][0].append(i)
            gather[inp][1].append(idx)
        self._gather = {inp: (np.array(pos), tuple(np.array(ix).T))
                        for inp, (pos, ix) in gather.items()}

    def vector(self, arrays: Mapping[str, Any]) -> np.ndarray:
        """The symbol values from input arrays by name (symbols of absent inputs are 0);
        :func:`~vsgen.derive.layout.symbol_values` by one gather per input."""
        out = np.zeros(len(self.names))
        for inp, (pos, idx) in self._gather.items():
            if inp in arrays:
                out[pos] = np.asarray(arrays[inp], dtype=float)[idx]
        return out

    def _function(self, exprs: Any) -> Callable[..., Any] | None:
        hit = self._compiled.get(id(exprs))
        if hit is None or hit[0] is not exprs:
            hit = (exprs, self._compile(list(exprs)))
            self._compiled[id(exprs)] = hit
        return hit[1]

    def _compile(self, flat: list[Any]) -> Callable[..., Any] | None:
        if self._args is None:
            return None
        texts = [str(e) for e in flat]
        if any("." in t for t in texts):        # a float constant: its text is rounded
            return None
        src = f"def f({self._args}):\n    return ({', '.join(texts)},)\n"
        ns: dict[str, Any] = {"__builtins__": {}}
        try:
            exec(compile(src, "<verify>", "exec"), ns)
        except _FALLBACK:
            return None
        fn: Callable[..., Any] = ns["f"]
        return fn

    def many(self, exprs: Any, vectors: np.ndarray) -> np.ndarray:
        """The values of ``exprs`` (flattened) at each row of ``vectors``: shape (k, n)."""
        vectors = np.atleast_2d(np.asarray(vectors, dtype=float))
        k = vectors.shape[0]
        f = self._function(exprs)
        if f is not None:
            try:
                with np.errstate(all="ignore"):
                    vals = f(*vectors.T)
                return np.stack([np.broadcast_to(np.asarray(v, dtype=float), (k,))
                                 for v in vals], axis=1)
            except (NameError, TypeError, *_FALLBACK):
                self._compiled[id(exprs)] = (exprs, None)
        return np.array([self(exprs, {"vector": v}) for v in vectors]).reshape(k, -1)
