"""The comparison of controllers: one table, as Markdown (``comparison.md``) and with rich."""
from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

from rich.table import Table

__all__ = ["ROWS", "comparison_rows", "comparison_markdown", "comparison_table"]

#: (summary key, label, format) in the order shown. Steady-state rows use t ≥ transient_s.
ROWS: tuple[tuple[str, str, str], ...] = (
    ("position_error_rms_m", "position error RMS, t ≥ transient (m)", ".4g"),
    ("max_position_error_m", "max position error, t ≥ transient (m)", ".4g"),
    ("orientation_error_rms_rad", "orientation error RMS, t ≥ transient (rad)", ".3g"),
    ("position_index_settle_s", "position RMS index settles (s)", ".3g"),
    ("orientation_index_settle_s", "orientation RMS index settles (s)", ".3g"),
    ("transient_max_orientation_error_rad", "max orientation error, t < transient (rad)", ".3g"),
    ("transient_orientation_error_rms_rad", "orientation error RMS, t < transient (rad)", ".3g"),
    ("thrust_rms_n", "thrust RMS, t ≥ transient (N)", ".4g"),
    ("torque_rms", "‖τ‖ RMS, t ≥ transient (rad/s²)", ".3g"),
    ("thrust_energy_n2s", "∫F² dt, whole run (N²·s)", ".4g"),
    ("torque_energy", "∫‖τ‖² dt, whole run (rad²/s³)", ".3g"),
    ("thrust_hf_fraction", "thrust power above cut-off (fraction)", ".3g"),
    ("torque_hf_fraction", "‖τ‖ power above cut-off (fraction)", ".3g"),
    ("thrust_tv_n_per_s", "thrust total variation (N/s)", ".3g"),
    ("torque_tv_radps2_per_s", "‖τ‖ total variation (rad/s³)", ".3g"),
    ("thrust_saturated_steps", "thrust saturated (steps)", "d"),
    ("angle_saturated_steps", "angle reference saturated (steps)", "d"),
    ("diverged", "diverged", ""),
    ("steps", "controller steps", "d"),
    ("wall_time_s", "wall time of the core run (s)", ".3g"),
)


def _cell(value: Any, fmt: str) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "–"
    if isinstance(value, bool) or fmt == "":
        return "yes" if value is True else "no" if value is False else str(value)
    return format(value, fmt)


def comparison_rows(summaries: Mapping[str, Mapping[str, Any]]) -> list[list[str]]:
    """Rows of the comparison: label, then one formatted cell per controller."""
    return [[label] + [_cell(s.get(key), fmt) for s in summaries.values()] for key, label, fmt in ROWS]


def comparison_markdown(summaries: Mapping[str, Mapping[str, Any]], title: str,
                        notes: Sequence[str] = ()) -> str:
    """The comparison as a Markdown document.

    Parameters
    ----------
    summaries : mapping of str to mapping
        Controller name → its ``summary.json`` content.
    title : str
        Heading.
    notes : sequence of str
        Lines added under the table.

    Returns
    -------
    str
    """
    head = ["index"] + list(summaries)
    lines = [f"# {title}", "", "| " + " | ".join(head) + " |",
             "|" + "|".join(["---"] + ["---:"] * len(summaries)) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in comparison_rows(summaries)]
    if notes:
        lines += [""] + [f"- {n}" for n in notes]
    return "\n".join(lines) + "\n"


def comparison_table(summaries: Mapping[str, Mapping[str, Any]], title: str) -> Table:
    """The comparison as a :class:`rich.table.Table`."""
    table = Table(title=title, title_justify="left")
    table.add_column("index")
    for name in summaries:
        table.add_column(name, justify="right")
    for row in comparison_rows(summaries):
        table.add_row(*row)
    return table
