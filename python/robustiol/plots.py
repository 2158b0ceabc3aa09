"""Pictures of Monte Carlo studies (matplotlib, imported when a function is called).

* :func:`robustness_map` — a metric against each parameter (scatter), or a 2-D heat map over
  two parameters; failed samples marked.
* :func:`histogram` — histogram or empirical CDF of a metric over the ``ok`` samples.
* :func:`envelope` — output envelopes over many re-simulated samples: the min/max band and
  quantile curves (the paper's Figs. 3–4 drawn for thousands of runs).
* :func:`compare_ecdf` — ECDFs of a metric for several designs (:func:`robustiol.compare`).

Every function returns the :class:`matplotlib.figure.Figure` it drew on.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from .engine import STATUS_NAMES
from .errors import InvalidInput

__all__ = ["robustness_map", "histogram", "envelope", "compare_ecdf"]

_FAIL_MARKERS = {"diverged": "x", "step_underflow": "v", "step_limit": "^", "singular_beta": "s", "cancelled": ".",
                 "left_box": "D"}


def _plt() -> Any:
    try:
        import matplotlib.pyplot as plt
    except ImportError:
        raise ImportError("robustiol.plots needs the package 'matplotlib': pip install matplotlib") from None
    return plt


def _figure(ax: Any, nrows: int = 1, ncols: int = 1, **kw: Any) -> tuple[Any, Any]:
    plt = _plt()
    if ax is not None:
        return ax.figure, ax
    fig, axes = plt.subplots(nrows, ncols, squeeze=False, **kw)
    return fig, axes


def robustness_map(
    result: Any,
    metric: str = "ise",
    *,
    parameters: Sequence[str] | None = None,
    heatmap: bool | None = None,
    bins: int = 25,
    statistic: str = "max",
    log: bool = False,
) -> Any:
    """A metric against the parameters.

    Parameters
    ----------
    result : MonteCarloResult
    metric : str
        A metric (``"ise"``: the largest over outputs) or column (``"ise[1]"``).
    parameters : sequence of str, optional
        Which parameters (default all).
    heatmap : bool, optional
        For two parameters, a heat map of ``statistic`` of the metric over a ``bins``×``bins``
        grid (default True for exactly two parameters); else one scatter axes per parameter.
    bins : int
        Heat-map cells per parameter.
    statistic : {"max", "mean", "median", "min"}
        What each heat-map cell shows.
    log : bool
        Logarithmic metric axis (or colour scale).

    Returns
    -------
    matplotlib.figure.Figure
        Scatter: one axes per parameter; heat map: the map and its colour bar.
    """
    names = list(result.parameter_names if parameters is None else parameters)
    unknown = [p for p in names if p not in result.parameter_names]
    if unknown or not names:
        raise InvalidInput(f"unknown parameters {unknown}; the result has {list(result.parameter_names)}")
    cols = [result.parameter_names.index(p) for p in names]
    v = result.values(metric)
    ok = result.ok & np.isfinite(v)
    fail = ~result.ok
    if heatmap is None:
        heatmap = len(names) == 2
    if heatmap:
        if len(names) != 2:
            raise InvalidInput(f"a heat map needs exactly two parameters, got {names}")
        from scipy.stats import binned_statistic_2d

        fig, axes = _figure(None)
        ax = axes[0, 0]
        x, y = result.theta[:, cols[0]], result.theta[:, cols[1]]
        rng = [[x.min(), x.max()], [y.min(), y.max()]]
        stat, xe, ye, _ = binned_statistic_2d(x[ok], y[ok], v[ok], statistic=statistic, bins=bins, range=rng)
        from matplotlib.colors import LogNorm

        norm = LogNorm() if log else None
        mesh = ax.pcolormesh(xe, ye, stat.T, norm=norm, shading="flat")
        fig.colorbar(mesh, ax=ax, label=f"{statistic} {metric}")
        _mark_failures(ax, result, x, y)
        ax.set_xlabel(names[0])
        ax.set_ylabel(names[1])
        ax.set_title(f"{metric}: {100 * result.fraction_ok():.1f} % ok")
        return fig
    fig, axes = _figure(None, 1, len(names), figsize=(4.5 * len(names), 3.6))
    top = np.nanmax(v[ok]) if ok.any() else 1.0
    for ax, p, j in zip(axes[0], names, cols):
        x = result.theta[:, j]
        ax.plot(x[ok], v[ok], ".", ms=3, alpha=0.6, label="ok")
        if fail.any():
            _mark_failures(ax, result, x, np.full(result.n, top))
        ax.set_xlabel(p)
        ax.set_ylabel(metric)
        if log:
            ax.set_yscale("log")
        if fail.any():
            ax.legend(loc="best", fontsize="small")
    fig.suptitle(f"{metric} over θ ({100 * result.fraction_ok():.1f} % ok)")
    fig.tight_layout()
    return fig


def _mark_failures(ax: Any, result: Any, x: np.ndarray, y: np.ndarray) -> None:
    for code, name in enumerate(STATUS_NAMES):
        if code == 0:
            continue
        sel = result.status == code
        if sel.any():
            ax.plot(x[sel], y[sel], _FAIL_MARKERS.get(name, "o"), color="tab:red", ms=5, label=f"{name} ({int(sel.sum())})")


def histogram(
    result: Any, metric: str = "ise", *, ecdf: bool = False, bins: int = 50, ax: Any = None, label: str | None = None, log: bool = False
) -> Any:
    """Histogram (or empirical CDF, ``ecdf=True``) of ``metric`` over the ``ok`` samples.

    Parameters
    ----------
    result : MonteCarloResult
    metric : str
        A metric (per-output: the largest over outputs) or a column (``"ise[1]"``).
    ecdf : bool
        Draw the empirical CDF instead of the histogram.
    bins : int
        Histogram bins.
    ax : matplotlib Axes, optional
        Draw there (e.g. several results on one axes).
    label : str, optional
        Legend label.
    log : bool
        Logarithmic metric axis.

    Returns
    -------
    matplotlib.figure.Figure
        One axes (or the figure of ``ax``).
    """
    v = result.values(metric)
    v = v[result.ok & np.isfinite(v)]
    fig, axes = _figure(ax)
    a = axes if ax is not None else axes[0, 0]
    if ecdf:
        xs = np.sort(v)
        a.step(xs, np.arange(1, xs.size + 1) / max(xs.size, 1), where="post", label=label)
        a.set_ylabel("fraction of ok samples ≤ value")
    else:
        a.hist(v, bins=bins, label=label)
        a.set_ylabel("samples")
    if log:
        a.set_xscale("log")
    a.set_xlabel(metric)
    a.set_title(f"{metric}: {v.size} ok samples of {result.n}")
    return fig


def envelope(
    trajectories: Any,
    *,
    what: str = "y",
    quantiles: Sequence[float] = (0.05, 0.5, 0.95),
    reference: Sequence[float] | None = None,
    names: Sequence[str] | None = None,
    samples: int = 0,
) -> Any:
    """Envelopes of re-simulated trajectories (:meth:`MonteCarloResult.trajectories`).

    Parameters
    ----------
    trajectories : TrajectorySet
    what : {"y", "u", "x"}
        Outputs, inputs or states.
    quantiles : sequence of float
        Quantile curves drawn over the samples at each time (NaN after an early stop is
        ignored).
    reference : (k,) array_like, optional
        A dashed line per axes (the set-point).
    names : sequence of str, optional
        Axis labels.
    samples : int
        Also draw the first ``samples`` trajectories thinly.

    Returns
    -------
    matplotlib.figure.Figure
        One axes per component; each has the min/max band, one line per quantile (plus the
        reference and sample lines).
    """
    if what not in ("y", "u", "x"):
        raise InvalidInput(f"what must be 'y', 'u' or 'x', got {what!r}")
    data = getattr(trajectories, what)
    if data.ndim != 3 or data.shape[0] == 0:
        raise InvalidInput("envelope needs at least one trajectory")
    t = trajectories.t
    k = data.shape[2]
    fig, axes = _figure(None, k, 1, figsize=(6.0, 2.6 * k), sharex=True)
    import warnings

    for j in range(k):
        ax = axes[j, 0]
        d = data[:, :, j]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN columns after early stops
            lo, hi = np.nanmin(d, axis=0), np.nanmax(d, axis=0)
            qs = np.nanquantile(d, list(quantiles), axis=0) if len(quantiles) else np.zeros((0, t.size))
        ax.fill_between(t, lo, hi, alpha=0.25, label=f"min–max of {d.shape[0]}")
        for q, curve in zip(quantiles, qs):
            ax.plot(t, curve, lw=1.5 if q == 0.5 else 1.0, label=f"q{q:g}")
        for i in range(min(samples, d.shape[0])):
            ax.plot(t, d[i], color="0.5", lw=0.4, alpha=0.6)
        if reference is not None:
            ax.axhline(float(np.asarray(reference, dtype=float).reshape(-1)[j]), ls="--", color="k", lw=0.8, label="reference")
        ax.set_ylabel(names[j] if names is not None else f"{what}[{j}]")
        if j == 0:
            ax.legend(loc="best", fontsize="small")
    axes[-1, 0].set_xlabel("t")
    fig.tight_layout()
    return fig


def compare_ecdf(comparison: Any, metric: str = "ise", *, ax: Any = None, log: bool = False) -> Any:
    """ECDFs of ``metric`` over the ``ok`` samples of each design of a
    :class:`~robustiol.montecarlo.Comparison`, one line per design on one axes.

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, axes = _figure(ax)
    a = axes if ax is not None else axes[0, 0]
    for name, res in comparison.results.items():
        v = res.values(metric)
        v = np.sort(v[res.ok & np.isfinite(v)])
        a.step(v, np.arange(1, v.size + 1) / res.n, where="post", label=f"{name} ({100 * res.fraction_ok():.1f} % ok)")
    a.set_xlabel(metric)
    a.set_ylabel("fraction of samples ≤ value (ok only)")
    if log:
        a.set_xscale("log")
    a.legend(loc="best", fontsize="small")
    return fig
