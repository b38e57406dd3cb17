"""Changing a running block's parameters between two windows (ROS-free).

How a block node takes the ``fit`` node's parameter updates (the sender is
:mod:`copd_twin.nodes.fit_node`, the receiver :class:`copd_twin.nodes.block_node.BlockNode`):

1. declare the parameters of :data:`RUNTIME` (those it reads) *without* ``read_only``;
2. in an ``add_on_set_parameters_callback``, validate with :func:`validate` (the config bounds,
   one-line reason on refusal: ``SetParametersResult(successful=False, reason=...)``) and keep
   the accepted values as pending, never touching the block mid-window;
3. before advancing the next window, replace the block: ``block = retune(block, state,
   pending)`` (same class, new Params, the state carried over), log "window k: lungs.E_T
   2.5 -> 2.75", and report it on diagnostics.

:func:`retune` keeps the alveolar pressure continuous when the lung elastance or volume offset
changes (V_A remapped so that E_T (V_A - V_0) is unchanged), so a new E_T / V_0 does not start
an artificial inflow transient; everything else simply takes effect from the next window.
"""

from __future__ import annotations

from .config import apply_overrides
from .params import Params

# parameters the fits estimate and a running twin may take at runtime
RUNTIME = ("lungs.alpha", "lungs.E_T", "lungs.V_0", "circulation.R_pa", "heart_rate.H_c",
           "chemoreflex.co2_span", "chemoreflex.o2_gain")


def grouped(changes: dict) -> dict:
    """{'lungs.E_T': 2.75} -> {'lungs': {'E_T': 2.75}}."""
    out = {}
    for name, value in changes.items():
        group, _, field = name.partition(".")
        out.setdefault(group, {})[field] = float(value)
    return out


def validate(params: Params, changes: dict) -> Params:
    """``params`` with ``changes`` applied, or ConfigError naming the key and its range."""
    return apply_overrides(params, grouped(changes), "runtime parameter update")


def retune(block, state: dict, changes: dict):
    """A block of the same class with ``changes`` applied; ``state`` is carried over (for the
    process block its V_A is remapped in place to keep P_A continuous)."""
    params = validate(block.params, changes)
    new = type(block)(params, block.scenario)
    old_l, new_l = block.params.lungs, params.lungs
    if "x" in state and block.name == "process" and (old_l.E_T, old_l.V_0) != (new_l.E_T,
                                                                                new_l.V_0):
        from ..model.process import Process
        i = Process.states.index("V_A")
        x = state["x"]
        x[i] = new_l.V_0 + old_l.E_T / new_l.E_T * (x[i] - old_l.V_0)
    return new
