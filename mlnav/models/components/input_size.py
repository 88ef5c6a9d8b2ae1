"""Shared input-size check for the architectures: (B, C, H, W) with H and W multiples of the
model's ``required_divisor`` (2**n for n poolings / strided stages).

The check runs in eager mode only: under tracing, scripting, ``torch.compile`` or
``torch.export`` (what ``torch.onnx.export`` uses) the shapes may be symbolic, and a Python
``raise`` on them would either bake a guard into the graph or break the export.
"""

from __future__ import annotations

import torch


def _is_building_graph() -> bool:
    """True while torch traces, scripts, compiles or exports the model (shapes not concrete)."""
    return bool(
        torch.jit.is_scripting()
        or torch.jit.is_tracing()
        or torch.compiler.is_compiling()
        or torch.compiler.is_exporting()
    )


def padded_size(size: int, divisor: int) -> int:
    """Smallest multiple of ``divisor`` that is ≥ ``size`` (the size to pad a crop to)."""
    return -(-size // divisor) * divisor


class DivisibleInputMixin:
    """Gives an ``nn.Module`` ``check_input_size(h, w)``, driven by its ``required_divisor``.

    Subclasses set ``required_divisor`` (int attribute or property) and call
    ``self.check_input(x)`` first thing in ``forward``.
    """

    required_divisor: int

    def check_input_size(self, h: int, w: int) -> None:
        """Raise ValueError, naming the padded size, if ``h`` or ``w`` is not a multiple."""
        d = self.required_divisor
        if h % d or w % d:
            raise ValueError(
                f"input {h}×{w} is not divisible by {d}; "
                f"pad to {padded_size(h, d)}×{padded_size(w, d)} "
                f"({type(self).__name__} needs height and width multiples of {d})"
            )

    def check_input(self, x: torch.Tensor) -> None:
        """Eager-mode check of a (B, C, H, W) input; a no-op while a graph is being built."""
        if _is_building_graph():
            return
        h, w = x.shape[-2:]
        # Symbolic sizes (torch.SymInt) are not ints: leave them to the exporter's shape checks.
        if isinstance(h, int) and isinstance(w, int):
            self.check_input_size(h, w)
