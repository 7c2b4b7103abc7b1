"""Figures of a study: robustness heatmaps, stability-region maps, the Pareto front of
two indices, and the tuning history. Each takes a DataFrame of runs (or of trials) and
returns the matplotlib Figure; :func:`save` writes it atomically."""
from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["heatmap", "stability_map", "pareto_front", "pareto_mask", "tuning_history", "by_axis", "save",
           "axis_order"]


def _fig(figsize=(5.6, 4.2)):
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt.figure(figsize=figsize, layout="constrained")


def _numeric(values) -> bool:
    import pandas as pd

    return pd.api.types.is_numeric_dtype(values) and not pd.api.types.is_bool_dtype(values)


def axis_order(df, key: str) -> list:
    """A column's values in axis order: sorted for numbers, as first met in run order for a
    categorical (string or boolean) column, i.e. the order the grid lists them."""
    col = df.sort_values("run")[key] if "run" in df else df[key]
    values = list(dict.fromkeys(col.dropna().tolist()))
    return sorted(values) if _numeric(df[key]) else values


def _tick(v) -> str:
    return f"{v:.3g}" if isinstance(v, (int, float, np.number)) and not isinstance(v, (bool, np.bool_)) else str(v)


def _pivot(df, x: str, y: str, value: str, agg: str, full=None):
    full = df if full is None else full
    table = df.pivot_table(index=y, columns=x, values=value, aggfunc=agg)
    return table.reindex(index=axis_order(full, y), columns=axis_order(full, x))


def _label(key: str) -> str:
    """The dotted key, its last three parts when long."""
    return key if len(key) <= 32 else "…" + ".".join(key.split(".")[-3:])


def heatmap(df, x: str, y: str, value: str = "position_error_rms_m", agg: str = "mean", title: str | None = None,
            log: bool | None = None):
    """``agg`` of ``value`` over the runs of each (``x``, ``y``) cell; unstable or refused
    runs (NaN indices) leave a cell blank when all its runs are so (hatched). ``log``: a
    logarithmic colour scale (None: when the cells span more than a factor of 10)."""
    from matplotlib.colors import LogNorm

    table = _pivot(df[df["stable"]], x, y, value, agg, full=df)
    fig = _fig()
    ax = fig.add_subplot()
    data = table.to_numpy(dtype=float)
    finite = data[np.isfinite(data)]
    if log is None:
        log = bool(finite.size) and finite.min() > 0 and finite.max() > 10 * finite.min()
    norm = LogNorm(finite.min(), finite.max()) if log and finite.size and finite.min() > 0 else None
    mesh = ax.imshow(data, origin="lower", aspect="auto", cmap="viridis", norm=norm)
    ax.set_facecolor("0.85")
    ax.set_xticks(range(len(table.columns)), [_tick(v) for v in table.columns], rotation=45)
    ax.set_yticks(range(len(table.index)), [_tick(v) for v in table.index])
    ax.set_xlabel(_label(x))
    ax.set_ylabel(_label(y))
    for (i, j), v in np.ndenumerate(data):
        if np.isfinite(v):  # white on the dark half of the colour map
            ax.text(j, i, f"{v:.3g}", ha="center", va="center", fontsize=7,
                    color="white" if mesh.norm(v) < 0.5 else "black")
    fig.colorbar(mesh, ax=ax, label=f"{agg} {value}")
    ax.set_title(title or f"{value} ({agg} over {int(df.groupby([x, y]).size().max())} runs per cell)", fontsize=9)
    return fig


def stability_map(df, x: str, y: str, title: str | None = None):
    """Fraction of runs of each (``x``, ``y``) cell that ran and did not diverge."""
    table = _pivot(df.assign(_s=df["stable"].astype(float)), x, y, "_s", "mean")
    fig = _fig()
    ax = fig.add_subplot()
    mesh = ax.imshow(table.to_numpy(dtype=float), origin="lower", aspect="auto", cmap="RdYlGn", vmin=0, vmax=1)
    ax.set_xticks(range(len(table.columns)), [_tick(v) for v in table.columns], rotation=45)
    ax.set_yticks(range(len(table.index)), [_tick(v) for v in table.index])
    ax.set_xlabel(_label(x))
    ax.set_ylabel(_label(y))
    fig.colorbar(mesh, ax=ax, label="fraction stable")
    ax.set_title(title or "stability region (ran, did not diverge)", fontsize=9)
    return fig


def pareto_mask(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Points not dominated when both ``a`` and ``b`` are minimised (NaN never on the front)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    ok = np.isfinite(a) & np.isfinite(b)
    mask = np.zeros(a.shape, bool)
    order = np.lexsort((b, a))
    best = np.inf
    for i in order:
        if ok[i] and b[i] < best:
            mask[i], best = True, b[i]
    return mask


def pareto_front(df, x: str = "position_error_rms_m", y: str = "thrust_rms_n", color: str | None = None,
                 title: str | None = None):
    """Every stable run in (``x``, ``y``), the non-dominated ones joined (both minimised)."""
    runs = df[df["stable"]]
    fig = _fig()
    ax = fig.add_subplot()
    if color and not _numeric(runs[color]):  # a categorical key: one colour per value
        for v in axis_order(runs, color):
            sel = runs[runs[color] == v]
            ax.scatter(sel[x], sel[y], s=10, alpha=0.7, label=f"{_label(color)} = {v}")
    else:
        c = runs[color] if color else None
        sc = ax.scatter(runs[x], runs[y], c=c, s=10, cmap="viridis", alpha=0.7)
        if color:
            fig.colorbar(sc, ax=ax, label=_label(color))
    front = runs[pareto_mask(runs[x].to_numpy(), runs[y].to_numpy())].sort_values(x)
    ax.plot(front[x], front[y], "r.-", lw=1.2, label=f"Pareto front ({len(front)})")
    ax.set_xlabel(x)
    ax.set_ylabel(y)
    ax.legend(fontsize=8)
    ax.set_title(title or f"{x} against {y}", fontsize=9)
    return fig


def by_axis(df, x: str, value: str = "position_error_rms_m", hue: str | None = None, title: str | None = None):
    """Mean (line) and 5–95 % band of ``value`` over the stable runs at each value of
    ``x`` (categorical ``x``: points in grid order), one line per value of ``hue``."""
    runs = df[df["stable"]]
    fig = _fig()
    ax = fig.add_subplot()
    xs = axis_order(df, x)
    pos = {v: (float(v) if _numeric(df[x]) else i) for i, v in enumerate(xs)}
    for label, sel in ([(None, runs)] if hue is None else [(h, runs[runs[hue] == h]) for h in axis_order(df, hue)]):
        g = sel.groupby(x)[value]
        stats = [(pos[v], g.get_group(v)) for v in xs if v in g.groups]
        if not stats:
            continue
        px = [p for p, _ in stats]
        line, = ax.plot(px, [s.mean() for _, s in stats], "o-", ms=4,
                        label=None if hue is None else f"{_label(hue)} = {_tick(label)}")
        ax.fill_between(px, [s.quantile(0.05) for _, s in stats], [s.quantile(0.95) for _, s in stats],
                        color=line.get_color(), alpha=0.2)
    if not _numeric(df[x]):
        ax.set_xticks(range(len(xs)), [_tick(v) for v in xs])
    ax.set_xlabel(_label(x))
    ax.set_ylabel(f"{value} (mean, 5–95 %)")
    if hue is not None:
        ax.legend(fontsize=8)
    ax.set_title(title or f"{value} against {_label(x)}", fontsize=9)
    return fig


def tuning_history(trials, value: str = "value", title: str | None = None):
    """Each trial's objective and the best so far (``trials``: a DataFrame with ``number``,
    ``value`` and ``feasible``)."""
    t = trials.sort_values("number")
    fig = _fig()
    ax = fig.add_subplot()
    feas = t["feasible"].astype(bool)
    ax.plot(t["number"][feas], t[value][feas], "o", ms=3, label="feasible trial")
    ax.plot(t["number"][~feas], t[value][~feas], "x", ms=3, color="0.6", label="infeasible (penalised)")
    best = np.minimum.accumulate(np.where(feas, t[value], np.inf))
    ax.step(t["number"], best, where="post", color="C3", label="best feasible")
    ax.set_yscale("log")
    ax.set_xlabel("trial")
    ax.set_ylabel(value)
    ax.legend(fontsize=8)
    ax.set_title(title or "tuning history", fontsize=9)
    return fig


def save(fig, path: str | Path) -> Path:
    """Write ``fig`` atomically (format from the suffix) and close it."""
    import matplotlib.pyplot as plt

    from quadadrc.files import atomic_write

    path = Path(path)
    try:
        return atomic_write(path, lambda p: fig.savefig(p, format=path.suffix[1:], dpi=120))
    finally:
        plt.close(fig)
