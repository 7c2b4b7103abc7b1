"""The comparison of runs (controllers, flight variants, any two output directories): one
table, as Markdown (``comparison.md``) and with rich. :data:`ROWS` are the paper model's
indices, :data:`FLIGHT_ROWS` the flight experiment's; :func:`rows_for` picks those present."""
from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

from rich.table import Table

__all__ = ["ROWS", "FLIGHT_ROWS", "rows_for", "comparison_rows", "comparison_markdown", "comparison_table"]

Row = tuple[str, str, str]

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
    ("torque_saturated_steps", "torque saturated (steps)", "d"),
    ("diverged", "diverged", ""),
    ("steps", "controller steps", "d"),
    ("wall_time_s", "wall time of the core run (s)", ".3g"),
)


#: The flight experiment's indices (figures 10–17 in numbers), t ≥ transient unless noted.
FLIGHT_ROWS: tuple[tuple[str, str, str], ...] = (
    ("position_error_rms_m", "position error RMS, t ≥ transient (m)", ".4g"),
    ("max_position_error_m", "max position error, t ≥ transient (m)", ".4g"),
    ("max_position_error_at_s", "max position error at t (s)", ".4g"),
    ("orientation_error_rms_rad", "orientation error RMS, t ≥ transient (rad)", ".3g"),
    ("yaw_error_rms_rad", "yaw error RMS, t ≥ transient (rad)", ".3g"),
    ("thrust_rms_n", "thrust RMS, t ≥ transient (N)", ".4g"),
    ("thrust_energy_n2s", "∫F² dt, whole run (N²·s)", ".4g"),
    ("aux_controls_rms_rad", "‖(θ*, φ*)‖ RMS, t ≥ transient (rad)", ".3g"),
    ("xi_x_hat_rms_mps2", "ξ̂x RMS, t ≥ transient (m/s²)", ".3g"),
    ("xi_y_hat_rms_mps2", "ξ̂y RMS, t ≥ transient (m/s²)", ".3g"),
    ("xi_z_hat_mean_mps2", "ξ̂z mean, t ≥ transient (m/s²; ≈ −g)", ".4g"),
    ("fan_closest_m", "closest approach to the fan (m)", ".3g"),
    ("xi_x_hat_near_fan_mps2", "ξ̂x mean while nearest the fan (m/s²)", ".3g"),
    ("thrust_hf_fraction", "thrust power above cut-off (fraction)", ".3g"),
    ("thrust_tv_n_per_s", "thrust total variation (N/s)", ".3g"),
    ("thrust_saturated_steps", "thrust saturated (outer ticks)", "d"),
    ("angle_saturated_steps", "angle reference saturated (outer ticks)", "d"),
    ("torque_saturated_steps", "mixer or PID sum saturated (inner steps)", "d"),
    ("longest_thrust_saturation_s", "longest thrust saturation (s)", ".3g"),
    ("mocap_dropped", "motion-capture frames dropped", "d"),
    ("link_lost", "link packets lost", "d"),
    ("diverged", "diverged", ""),
    ("steps", "outer-loop steps", "d"),
    ("inner_steps", "inner-loop steps", "d"),
    ("wall_time_s", "wall time of the core run (s)", ".3g"),
    ("real_time_factor", "× real time", ",.0f"),
)


def rows_for(summaries: Mapping[str, Mapping[str, Any]]) -> tuple[Row, ...]:
    """The rows of :data:`ROWS` and :data:`FLIGHT_ROWS` (in that order, once each) that at
    least one summary has: a table for any mix of paper-model and flight runs."""
    seen, out = set(), []
    for key, label, fmt in ROWS + FLIGHT_ROWS:
        if key not in seen and any(key in s for s in summaries.values()):
            seen.add(key)
            out.append((key, label, fmt))
    return tuple(out)


#: Longest cell text shown for a value that is not what its row expects (a hand-edited summary).
_CELL_MAX = 24


def _cell(value: Any, fmt: str) -> str:
    """One value as its row formats it; a value of another type is shown as text, cut."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "–"
    if isinstance(value, bool) or fmt == "":
        text = "yes" if value is True else "no" if value is False else str(value)
    else:
        try:
            text = format(value, fmt)
        except (TypeError, ValueError, OverflowError):
            text = str(value)
    return text if len(text) <= _CELL_MAX else text[:_CELL_MAX - 1] + "…"


def _diverged_cell(summary: Mapping[str, Any]) -> str:
    """"yes, t = 0.5 s" for a run that diverged (the core's time, else where its signals end)."""
    at = summary.get("diverged_at_s", summary.get("finite_until_s"))
    if summary.get("diverged") is True and isinstance(at, (int, float)) and not isinstance(at, bool):
        return f"yes, t = {_cell(at, '.4g')} s"
    return _cell(summary.get("diverged"), "")


def comparison_rows(summaries: Mapping[str, Mapping[str, Any]], rows: Sequence[Row] = ROWS) -> list[list[str]]:
    """Rows of the comparison: label, then one formatted cell per run ("diverged" with its time)."""
    return [[label] + [_diverged_cell(s) if key == "diverged" else _cell(s.get(key), fmt)
                       for s in summaries.values()] for key, label, fmt in rows]


def _md(text: str) -> str:
    """A table cell for Markdown: no line breaks, ``|`` escaped."""
    return " ".join(str(text).split()).replace("|", "\\|")


def comparison_markdown(summaries: Mapping[str, Mapping[str, Any]], title: str,
                        notes: Sequence[str] = (), rows: Sequence[Row] = ROWS) -> str:
    """The comparison as a Markdown document.

    Parameters
    ----------
    summaries : mapping of str to mapping
        Controller name → its ``summary.json`` content.
    title : str
        Heading.
    notes : sequence of str
        Lines added under the table.
    rows : sequence of (key, label, format)
        The indices shown (default :data:`ROWS`).

    Returns
    -------
    str
    """
    head = ["index"] + list(summaries)
    lines = [f"# {' '.join(title.split())}", "", "| " + " | ".join(map(_md, head)) + " |",
             "|" + "|".join(["---"] + ["---:"] * len(summaries)) + "|"]
    lines += ["| " + " | ".join(map(_md, r)) + " |" for r in comparison_rows(summaries, rows)]
    if notes:
        lines += [""] + [f"- {' '.join(str(n).split())}" for n in notes]
    return "\n".join(lines) + "\n"


def comparison_table(summaries: Mapping[str, Mapping[str, Any]], title: str, rows: Sequence[Row] = ROWS) -> Table:
    """The comparison as a :class:`rich.table.Table`."""
    from rich.markup import escape

    table = Table(title=escape(title), title_justify="left")
    table.add_column("index")
    for name in summaries:
        table.add_column(escape(str(name)), justify="right")
    for row in comparison_rows(summaries, rows):
        table.add_row(*map(escape, row))
    return table
