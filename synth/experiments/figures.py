"""Figures of the sec. 6 experiments (paper figs. 2-6), matplotlib with the Agg backend.

Every function draws from :class:`~synth.experiments.walks.WalkResult` objects (the push
map, the robustness convergence and the stride-level layer's robustness comparison from
:class:`~synth.experiments.robustness.RobustnessResult` objects), writes
one PNG (``DPI`` dots per inch, sizes in inches below) and returns its path. Angles are
shown in degrees, rates in deg/s, positions in m, times in s. The walk figures take
``paper_figure`` (e.g. ``"2"``): the number of the paper's figure they redraw, shown
first in the title.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # headless; before pyplot is imported

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from modelgen.runtime import GeneratedModel
from synth.errors import InvalidInput  # noqa: E402
from synth.experiments.paper import YawComparison  # noqa: E402
from synth.experiments.robustness import RobustnessResult  # noqa: E402
from synth.experiments.walks import WalkResult  # noqa: E402

__all__ = [
    "DPI",
    "body_frames",
    "com_top_view",
    "convergence",
    "estimation_errors",
    "failure_label",
    "full_state_and_modulo_yaw",
    "phase_portraits",
    "push_map",
    "robustness_convergence",
    "robustness_figures",
    "skeleton",
    "stick_strip",
    "stride_layer_robustness",
    "stride_layer_walks",
    "velocity_estimation_errors",
    "yaw_comparison",
    "yaw_roll_portraits",
]

#: Resolution of the PNGs (dots per inch); with the sizes below, text of 10 pt is about
#: 14 px high: readable at 100 % zoom.
DPI = 100
_WIDE = (13.0, 4.6)
_TALL = (13.0, 8.0)
_RAD2DEG = 180.0 / np.pi


def _save(fig: Figure, path: str | Path, paper_figure: str | None = None) -> Path:
    # the paper's figure number leads the title, so a figure read alone says what it redraws
    if paper_figure:
        title = fig.get_suptitle()  # empty when the figure titles its axes only
        fig.suptitle(f"Paper fig. {paper_figure}" + (f" | {title}" if title else ""))
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=DPI)
    plt.close(fig)
    return out


def _trace(result: WalkResult) -> Any:
    if result.trace is None or result.trace.t.size == 0:
        raise InvalidInput(f"{result.model}: walk {result.name!r} has no recorded trace to plot")
    return result.trace


def _impacts(ax: Any, result: WalkResult, t_max: float | None = None) -> None:
    for t in result.t_starts[1:]:
        if t_max is None or t <= t_max:
            ax.axvline(t, color="0.75", lw=0.6, ls=":", zorder=0)


def phase_portraits(
    result: WalkResult, path: str | Path, *, early_steps: int = 5, paper_figure: str | None = None
) -> Path:
    """Torso yaw, roll and pitch against their rates (figs. 2-3).

    The first ``early_steps`` steps and the rest are drawn in two colours, so that the
    convergence onto the limit cycle shows; the start is marked.
    """
    tr = _trace(result)
    planar = bool(np.ptp(tr.torso_euler[:, :2]) == 0.0)  # a planar model: pitch only
    components = ((2, "pitch"),) if planar else ((0, "yaw"), (1, "roll"), (2, "pitch"))
    size = (6.0, 4.6) if planar else _WIDE
    fig, axes = plt.subplots(1, len(components), figsize=size, layout="constrained", squeeze=False)
    early = tr.step < early_steps
    for ax, (i, label) in zip(axes[0], components, strict=True):
        a, da = tr.torso_euler[:, i] * _RAD2DEG, tr.torso_euler_rate[:, i] * _RAD2DEG
        ax.plot(a[early], da[early], lw=0.8, color="tab:orange", label=f"steps 1-{early_steps}")
        if (~early).any():
            ax.plot(
                a[~early],
                da[~early],
                lw=0.8,
                color="tab:blue",
                label=f"steps {early_steps + 1}-{result.steps}",
            )
        ax.plot(a[0], da[0], "o", color="k", ms=5, label="start")
        ax.set_xlabel(f"torso {label} (deg)")
        ax.set_ylabel(f"torso {label} rate (deg/s)")
        ax.set_title(f"torso {label}")
        ax.grid(alpha=0.3)
    axes[0][0].legend(loc="best", fontsize=9)
    fig.suptitle(_title(result, "phase portraits"))
    return _save(fig, path, paper_figure)


def _title(result: WalkResult, what: str) -> str:
    status = (
        f"{result.steps} steps, survived"
        if result.survived
        else f"fell in step {result.failure.step if result.failure else '?'}"
    )
    return f"{result.model}, {result.name}: {what} ({status})"


def velocity_estimation_errors(
    result: WalkResult,
    path: str | Path,
    *,
    steps: int = 5,
    model: GeneratedModel | None = None,
    paper_figure: str | None = None,
) -> Path:
    """Velocity-estimate errors ``dq - dq_hat`` over the first ``steps`` steps (fig. 2).

    Left: each coordinate's error (rad/s); right: their Euclidean norm on a log scale.
    ``model`` (optional) names the coordinates in the legend.
    """
    tr = _trace(result)
    sel = tr.step < steps
    n_q = tr.x.shape[1] // 2
    names = list(model.coordinates) if model is not None else [f"q{i}" for i in range(n_q)]
    err = tr.x[sel, n_q:] - tr.x_hat[sel, n_q:]
    t = tr.t[sel]
    fig, (ax, ax_log) = plt.subplots(1, 2, figsize=_WIDE, layout="constrained")
    for i in range(n_q):
        ax.plot(t, err[:, i], lw=1.0, label=f"d{names[i]}")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("velocity estimation error (rad/s)")
    ax.set_title(f"each velocity, first {steps} steps")
    ax.legend(loc="upper right", fontsize=8, ncol=2)
    ax.grid(alpha=0.3)
    norm = np.linalg.norm(err, axis=1)
    ax_log.semilogy(t, np.maximum(norm, 1e-16), color="k", lw=1.0, label="|dq - dq_hat|")
    ax_log.set_xlabel("time (s)")
    ax_log.set_ylabel("norm of velocity estimation error (rad/s)")
    ax_log.set_title("norm (log scale; impacts dotted)")
    ax_log.legend(loc="upper right", fontsize=9)
    ax_log.grid(alpha=0.3, which="both")
    for a in (ax, ax_log):
        _impacts(a, result, float(t[-1]))
    fig.suptitle(_title(result, "velocity estimation errors"))
    return _save(fig, path, paper_figure)


def convergence(
    results: Mapping[str, WalkResult] | Sequence[WalkResult],
    path: str | Path,
    *,
    threshold: float | None = None,
    paper_figure: str | None = None,
) -> Path:
    """Distance to the orbit and estimation error per step start, several walks (log).

    A walk that fell ends with an ``x`` at its failing step; a push is shaded;
    ``threshold`` (e.g. the recovery distance) is drawn as a dashed line.
    """
    items = (
        list(results.items()) if isinstance(results, Mapping) else [(r.name, r) for r in results]
    )
    fig, (ax_d, ax_e) = plt.subplots(1, 2, figsize=_WIDE, layout="constrained")
    for label, res in items:
        k = np.arange(res.steps + 1)
        d, e = res.distances(), res.estimation_errors()
        (line,) = ax_d.semilogy(k, np.maximum(d, 1e-16), ".-", lw=1.0, ms=3, label=label)
        ax_e.semilogy(
            k, np.maximum(e, 1e-16), ".-", lw=1.0, ms=3, color=line.get_color(), label=label
        )
        if res.failure is not None:
            for ax, v in ((ax_d, d[-1]), (ax_e, e[-1])):
                ax.plot(
                    res.failure.step,
                    max(v, 1e-16),
                    "x",
                    color=line.get_color(),
                    ms=10,
                    mew=2,
                    label=f"{label}: fell ({res.failure.error})",
                )
        if res.push is not None:
            for ax in (ax_d, ax_e):
                ax.axvspan(
                    res.push.step - 1,
                    res.push.step,
                    color="tab:red",
                    alpha=0.12,
                    label=f"{label}: pushed step {res.push.step}",
                )
    yaw = any(r.modulo_yaw and r.distance_modulo_yaw is not None for _, r in items)
    suffix = " (modulo yaw)" if yaw else ""
    ax_d.set_ylabel(f"distance to the orbit{suffix} (rad, rad/s)")
    ax_e.set_ylabel(f"estimation error |x - x_hat|{suffix} (rad, rad/s)")
    if threshold is not None:
        ax_d.axhline(threshold, color="k", ls="--", lw=0.8, label=f"recovery {threshold:g}")
    _per_step_axes(((ax_d, "distance at each step start"), (ax_e, "estimation error")))
    fig.suptitle(f"{items[0][1].model}: convergence per step")
    return _save(fig, path, paper_figure)


def _per_step_axes(panels: Sequence[tuple[Any, str]]) -> None:
    """Title, step axis, grid and legend of each ``(axes, title)`` of a per-step figure."""
    for ax, title in panels:
        ax.set_xlabel("step (impacts so far)")
        ax.set_title(title)
        ax.grid(alpha=0.3, which="both")
        ax.legend(loc="best", fontsize=8)


def yaw_comparison(
    comparison: YawComparison, path: str | Path, *, paper_figure: str | None = None
) -> Path:
    """Figs. 4-5: yaw estimation error, heading and estimation error modulo yaw per step."""
    runs = (("with IMU yaw", comparison.with_yaw), ("without IMU yaw", comparison.without_yaw))
    if any(r.yaw_estimation_error is None for _, r in runs):
        raise InvalidInput(f"{comparison.with_yaw.model}: the model has no yaw coordinate")
    fig, axes = plt.subplots(1, 3, figsize=_WIDE, layout="constrained")
    for label, res in runs:
        k = np.arange(res.steps + 1)
        assert res.yaw_estimation_error is not None
        axes[0].plot(k, res.yaw_estimation_error * _RAD2DEG, ".-", ms=3, lw=1.0, label=label)
        axes[1].plot(k, res.heading * _RAD2DEG, ".-", ms=3, lw=1.0, label=label)
        e = res.estimation_error_modulo_yaw
        assert e is not None
        axes[2].semilogy(k, np.maximum(e, 1e-16), ".-", ms=3, lw=1.0, label=label)
    labels = (
        ("yaw estimation error qz - qz_hat (deg)", "yaw estimation error"),
        ("heading: stride-mean torso yaw (deg)", "heading"),
        ("estimation error without yaw (rad, rad/s)", "estimation error, yaw excluded"),
    )
    last = comparison.last
    n = comparison.without_yaw.steps
    for ax, (ylabel, title) in zip(axes, labels, strict=True):
        ax.set_xlabel("step (impacts so far)")
        ax.set_ylabel(ylabel)
        ax.set_title(title)
        ax.grid(alpha=0.3, which="both")
        if n > last:
            ax.axvspan(n - last, n, color="0.85", alpha=0.5, label=f"last {last} steps")
        ax.legend(loc="best", fontsize=9)
    fig.suptitle(f"{comparison.with_yaw.model}: measurements with and without the IMU yaw")
    return _save(fig, path, paper_figure)


def com_top_view(
    results: Mapping[str, WalkResult], path: str | Path, *, paper_figure: str | None = None
) -> Path:
    """Fig. 6: top view of the centre-of-mass path (world y forward, x to the right).

    The axes are not to scale (the sway is centimetres over metres of walking); footholds
    are marked.
    """
    fig, ax = plt.subplots(figsize=(13.0, 5.0), layout="constrained")
    for label, res in results.items():
        tr = _trace(res)
        (line,) = ax.plot(tr.com[:, 1], tr.com[:, 0], lw=1.2, label=f"{label}: COM")
        ax.plot(
            tr.feet[:, 1],
            tr.feet[:, 0],
            "s",
            ms=3,
            color=line.get_color(),
            alpha=0.5,
            label=f"{label}: footholds",
        )
    ax.plot(0.0, 0.0, "ko", ms=5, label="start (first stance foot)")
    ax.set_xlabel("world y, walking direction (m)")
    ax.set_ylabel("world x, lateral (m)")
    ax.set_title(
        f"{next(iter(results.values())).model}: centre-of-mass path, top view (axes not to scale)"
    )
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=9)
    return _save(fig, path, paper_figure)


def stride_layer_walks(
    with_layer: WalkResult,
    continuous: WalkResult,
    path: str | Path,
    *,
    paper_figure: str | None = None,
) -> Path:
    """One walk with the stride-level layer and without it: full-state distance, heading.

    Left: the distance to the orbit at each step start, yaw included, on a log scale (a
    continuous design stable only modulo yaw settles at a new heading, so its full-state
    distance stays up). Right: the heading (stride-averaged torso yaw, deg; defined from the
    first full stride on). A push is shaded; a fall ends in an ``x``.
    """
    fig, (ax_d, ax_h) = plt.subplots(1, 2, figsize=_WIDE, layout="constrained")
    runs = (("with the stride-level layer", with_layer), ("continuous only", continuous))
    for label, res in runs:
        k = np.arange(res.steps + 1)
        d = np.maximum(res.distance, 1e-16)
        (line,) = ax_d.semilogy(k, d, ".-", lw=1.0, ms=3, label=label)
        ax_h.plot(k, res.heading * _RAD2DEG, ".-", lw=1.0, ms=3, color=line.get_color(),
                  label=label)  # fmt: skip
        if res.failure is not None:
            fell = f"{label}: fell ({res.failure.error})"
            ax_d.plot(res.failure.step, d[-1], "x", color=line.get_color(), ms=10, mew=2,
                      label=fell)  # fmt: skip
    push = with_layer.push
    if push is not None:
        for ax in (ax_d, ax_h):
            ax.axvspan(push.step - 1, push.step, color="tab:red", alpha=0.12,
                       label=f"pushed step {push.step}")  # fmt: skip
    ax_d.set_ylabel("distance to the orbit, full state (rad, rad/s)")
    ax_h.set_ylabel("heading: stride-mean torso yaw (deg)")
    _per_step_axes(((ax_d, "distance at each step start"), (ax_h, "heading")))
    fig.suptitle(f"{with_layer.model}: {with_layer.name}, with and without the stride-level layer")
    return _save(fig, path, paper_figure)


def stride_layer_robustness(
    with_layer: RobustnessResult, continuous: RobustnessResult, path: str | Path
) -> Path:
    """Two robustness measurements side by side: with the stride-level layer and without.

    Left: the basin per size, the fraction converged (solid bars) and the fraction that
    did not fall (outlined), all modes and feedbacks pooled, each in its own metric
    (``distance_metric``: a continuous design stable modulo yaw converges modulo yaw).
    Middle: the paper's push, relative distance after each stride (log). Right: the push
    tolerance per direction (a direction that falls unpushed shows 0).
    """
    runs = (("with the stride-level layer", with_layer), ("continuous only", continuous))
    s = with_layer.settings
    fig, (ax_b, ax_p, ax_t) = plt.subplots(1, 3, figsize=_WIDE, layout="constrained")
    sizes = [float(e) for e in s.epsilons]
    names = list(with_layer.push_tolerance)  # the directions, in the measurement's order
    x = np.arange(len(sizes))
    width = 0.38
    for i, (label, res) in enumerate(runs):
        colour = f"C{i}"
        at = x + (i - 0.5) * width
        done = _pooled(res, lambda o: o.converged)
        alive = _pooled(res, lambda o: o.survived)
        ax_b.bar(at, [done[e] for e in sizes], width, color=colour, label=f"{label}: converged")
        ax_b.bar(at, [alive[e] for e in sizes], width, fill=False, edgecolor=colour, lw=1.5,
                 label=f"{label}: did not fall")  # fmt: skip
        paper = res.paper_push
        d = np.maximum(np.asarray(paper.distances, dtype=float), 1e-16)
        metric = res.distance_metric.replace("_", " ")
        if d.size:
            ax_p.semilogy(np.arange(1, d.size + 1), d, ".-", color=colour, lw=1.2,
                          label=f"{label} ({metric})")  # fmt: skip
        if paper.failure is not None:
            ax_p.plot(d.size + 1, d[-1] if d.size else 1.0, "x", color=colour, ms=10, mew=2,
                      label=f"{label}: fell ({paper.failure['error']})")  # fmt: skip
        forces = [res.push_tolerance.get(n) or 0.0 for n in names]
        ax_t.bar(np.arange(len(names)) + (i - 0.5) * width, forces, width, color=colour,
                 label=label)  # fmt: skip
    ax_b.set_xticks(x, [f"{e:g}" for e in sizes])
    ax_b.set_xlabel("perturbation size (relative)")
    ax_b.set_ylabel("fraction of the basin runs")
    ax_b.set_ylim(0.0, 1.05)
    ax_b.set_title(f"basin ({s.n} per size, mode and feedback; {s.strides} strides)")
    pushed = (s.push_step - 1) // with_layer.stride_steps + 1
    ax_p.axvspan(pushed - 1, pushed, color="tab:red", alpha=0.12, label="pushed stride")
    ax_p.axhline(s.converged, color="k", ls="--", lw=0.8, label=f"converged {s.converged:g}")
    ax_p.set_yscale("log")
    ax_p.set_xlabel("stride")
    ax_p.set_ylabel("relative distance to the orbit (each run's metric)")
    ax_p.set_title(f"the paper's push ({with_layer.paper_push.spec.force[0]:g} N along x)")
    ax_t.set_xticks(np.arange(len(names)), names)
    ax_t.set_ylabel("largest push survived (N)")
    ax_t.set_title(f"push tolerance ({s.push_duration:.0%} of step {s.push_step})")
    for ax in (ax_b, ax_p, ax_t):
        ax.grid(alpha=0.3, which="both")
        ax.legend(loc="best", fontsize=7)
    ax_b.legend(loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=2, fontsize=7)
    fig.suptitle(f"{with_layer.model}: robustness with and without the stride-level layer "
                 f"(mu = {s.mu:g})")  # fmt: skip
    return _save(fig, path)


def _pooled(result: RobustnessResult, keep: Any) -> dict[float, float]:
    """``{eps: fraction of the basin runs (all modes and feedbacks) for which keep(run)}``."""
    out: dict[float, list[bool]] = {}
    for run in result.basin_runs:
        out.setdefault(float(run.spec.eps), []).append(bool(keep(run)))
    return {eps: float(np.mean(flags)) for eps, flags in out.items()}


# ---------------------------------------------------------------------- stick figures
def body_frames(
    model: GeneratedModel, spec: Any, domain: str, q: Any, stance_foot: Any = (0.0, 0.0, 0.0)
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """World frame ``(origin (3,), R (3, 3))`` of every body at ``q``, m.

    From the model's body rotations and the spec's joint offsets: the stance foot at
    ``stance_foot`` fixes its body's origin, origins follow up and down the kinematic
    tree (``o_child = o_parent + R_parent origin_joint``).
    """
    q = np.asarray(q, dtype=float)
    R = model.body_rotations(q)
    meta = next(d for d in model.meta["domains"] if d["name"] == domain)
    pts_by_name = {p.name: p for p in spec.points}
    joint_of = {j.child: j for j in spec.joints}
    stance = pts_by_name[meta["stance"]]
    origin: dict[str, np.ndarray] = {
        stance.body: np.asarray(stance_foot, float) - R[stance.body] @ np.asarray(stance.position)
    }
    body = stance.body
    while body in joint_of:  # up to the base
        j = joint_of[body]
        origin[j.parent] = origin[body] - R[j.parent] @ np.asarray(j.origin)
        body = j.parent
    pending = [spec.base_body]
    while pending:  # down the whole tree
        parent = pending.pop()
        for j in spec.joints:
            if j.parent == parent:
                origin[j.child] = origin[parent] + R[parent] @ np.asarray(j.origin)
                pending.append(j.child)
    return {b: (origin[b], R[b]) for b in model.bodies}


def skeleton(
    model: GeneratedModel, spec: Any, domain: str, q: Any, stance_foot: Any = (0.0, 0.0, 0.0)
) -> tuple[dict[str, np.ndarray], list[tuple[np.ndarray, np.ndarray, int]]]:
    """Body-frame origins and the segments of a stick figure at ``q`` (world, m).

    The bodies' frames are :func:`body_frames`; segments join each joint to its
    parent's origin and each named point to its body's origin, plus the base body from
    its origin to twice its centre of mass (the top of a torso).

    Returns:
        ``(points, segments)``: world positions of the named points recomputed from the
        chain, and ``(a, b, chain)`` segments with ``chain`` the index of the contact
        whose leg the segment belongs to (``-1`` for the base body).
    """
    frames = body_frames(model, spec, domain, q, stance_foot)
    origin = {b: o for b, (o, _) in frames.items()}
    R = {b: r for b, (_, r) in frames.items()}
    pts_by_name = {p.name: p for p in spec.points}
    joint_of = {j.child: j for j in spec.joints}

    def chain(b: str) -> set[str]:
        out = {b}
        while b in joint_of:
            b = joint_of[b].parent
            out.add(b)
        return out

    legs = [chain(pts_by_name[c].body) - {spec.base_body} for c in model.meta["contacts"]]

    def leg(b: str) -> int:
        return next((i for i, s in enumerate(legs) if b in s), -1)

    segments: list[tuple[np.ndarray, np.ndarray, int]] = []
    for j in spec.joints:
        a, b = origin[j.parent], origin[j.child]
        if np.linalg.norm(b - a) > 1e-9:
            segments.append((a, b, leg(j.child)))
    points: dict[str, np.ndarray] = {}
    for p in spec.points:
        points[p.name] = origin[p.body] + R[p.body] @ np.asarray(p.position)
        segments.append((origin[p.body], points[p.name], leg(p.body)))
    base = next(b for b in spec.bodies if b.name == spec.base_body)
    top = origin[base.name] + R[base.name] @ (2.0 * np.asarray(base.com))
    if np.linalg.norm(top - origin[base.name]) > 1e-9:
        segments.append((origin[base.name], top, -1))
    return points, segments


def stick_strip(
    model: GeneratedModel,
    spec: Any,
    result: WalkResult,
    path: str | Path,
    *,
    count: int = 10,
    steps: int = 4,
    paper_figure: str | None = None,
) -> Path:
    """Fig. 6: snapshots of the walk over its first ``steps`` steps, side and front views.

    Side view (world y-z) and front view (world x-z, 3D models only); snapshot ``n`` is
    shifted by ``n`` times a fixed offset along the horizontal axis so that the figures
    do not overlap (the offsets are stated on the axis labels).
    """
    tr = _trace(result)
    last = min(steps, result.steps) - 1
    t_end = result.t_starts[last + 1]
    times = np.linspace(0.0, t_end, count)
    idx = [int(np.argmin(np.abs(tr.t - t))) for t in times]
    colours = ("tab:red", "tab:blue", "tab:green", "tab:purple")
    planar = int(model.meta.get("dimension", 3)) == 2  # no front view
    fig, axes = plt.subplots(
        1 if planar else 2,
        1,
        figsize=(13.0, 4.6) if planar else _TALL,
        layout="constrained",
        squeeze=False,
    )
    ax_s, ax_f = axes[0][0], (None if planar else axes[1][0])
    spread, side_spread = 0.6, 0.4
    z_top = 0.0
    for n, i in enumerate(idx):
        k = int(tr.step[i])
        domain = tr.domain[k]
        q = tr.x[i, : model.n_q]
        _, segs = skeleton(model, spec, domain, q, tr.feet[k])
        shade = 0.35 + 0.65 * n / max(count - 1, 1)
        top = max(max(a[2], b[2]) for a, b, _ in segs)
        z_top = max(z_top, top)
        views = [(ax_s, 1, n * side_spread)] + ([] if ax_f is None else [(ax_f, 0, n * spread)])
        for a, b, c in segs:
            colour = "0.25" if c < 0 else colours[c % len(colours)]
            for ax, axis, shift in views:
                ax.plot(
                    [a[axis] + shift, b[axis] + shift],
                    [a[2], b[2]],
                    color=colour,
                    lw=2.0,
                    alpha=shade,
                )
        ax_s.text(
            tr.com[i, 1] + n * side_spread, top + 0.04, f"{tr.t[i]:.2f} s", ha="center", fontsize=8
        )
        if ax_f is not None:
            ax_f.text(
                tr.com[i, 0] + n * spread, top + 0.04, f"{tr.t[i]:.2f} s", ha="center", fontsize=8
            )
    names = [c.replace("_", " ") for c in model.meta["contacts"]]
    handles = [
        plt.Line2D([], [], color=colours[i % len(colours)], lw=2, label=f"{nm} leg")
        for i, nm in enumerate(names)
    ]
    handles.append(plt.Line2D([], [], color="0.25", lw=2, label="torso"))
    for ax in (ax_s, ax_f):
        if ax is None:
            continue
        ax.axhline(0.0, color="k", lw=0.8)
        ax.set_aspect("equal")
        ax.set_ylim(-0.05, z_top + 0.15)
        ax.set_ylabel("world z (m)")
        ax.grid(alpha=0.3)
        ax.legend(handles=handles, loc="upper left", fontsize=9, bbox_to_anchor=(1.01, 1.0))
    ax_s.set_xlabel(f"world y, walking direction (m; snapshot n shifted by n x {side_spread} m)")
    ax_s.set_title("side view (later snapshots darker)")
    if ax_f is not None:
        ax_f.set_xlabel(f"world x, lateral (m; snapshot n shifted by n x {spread} m)")
        ax_f.set_title("front view, seen from behind (x to the right)")
    fig.suptitle(_title(result, f"{count} snapshots over the first {last + 1} steps"))
    return _save(fig, path, paper_figure)


def failure_label(failure: Mapping[str, Any]) -> str:
    """A short label of how a run fell (its error class, the contact case by message)."""
    error, message = failure["error"], failure.get("message", "")
    if error == "ContactInfeasible":
        return "slip" if "friction" in message else "lift-off"
    return {
        "GuardNotReached": "no touchdown",
        "FootScuff": "scuff",
        "IntegrationFailed": "integration",
        "DecouplingSingular": "singular",
    }.get(error, error)


def push_map(result: RobustnessResult, path: str | Path) -> Path:
    """Push survival over force and onset, frontal and sagittal, both signs.

    One panel per axis (world x frontal, y sagittal); the horizontal axis is the signed
    force (N), the vertical one the window's opening within the pushed step (fraction
    of the step). Green circles survived, red crosses fell (labelled by how); the dashed
    lines are the bisected push tolerances (window at the start of the step).
    """
    fig, axes = plt.subplots(1, 2, figsize=_WIDE, sharey=True)
    s = result.settings
    for ax, axis, names in ((axes[0], 0, ("+x", "-x")), (axes[1], 1, ("+y", "-y"))):
        for run in result.push_map:
            force = run.spec.force[axis]
            if run.spec.force[1 - axis] != 0.0 or force == 0.0:
                continue
            if run.failure is None:
                ax.plot(force, run.spec.onset, "o", color="tab:green", ms=9)
            else:
                ax.plot(force, run.spec.onset, "x", color="tab:red", ms=10, mew=2)
                ax.annotate(failure_label(run.failure), (force, run.spec.onset),
                            textcoords="offset points", xytext=(0, 7), ha="center",
                            fontsize=8, color="tab:red")  # fmt: skip
        found = []
        for name in names:
            value = result.push_tolerance.get(name)
            found.append(f"{name} {'falls unpushed' if value is None else f'{value:.0f} N'}")
            if value is not None:
                sign = 1.0 if name[0] == "+" else -1.0
                ax.axvline(sign * value, color="0.3", ls="--", lw=1.0)
        ax.set_title("push tolerance (onset 0): " + ", ".join(found), fontsize=10)
        ax.axvline(0.0, color="0.8", lw=0.8)
        ax.set_xlabel(
            f"push force along world {'xy'[axis]} ({'frontal' if axis == 0 else 'sagittal'}), N"
        )
        ax.grid(alpha=0.3)
    axes[0].set_ylabel(f"window opening, fraction of step {s.push_step}")
    axes[0].set_ylim(-0.1, 1.0)
    ax_handles = [
        plt.Line2D([], [], marker="o", color="tab:green", ls="", label="survived"),
        plt.Line2D([], [], marker="x", color="tab:red", ls="", mew=2, label="fell"),
        plt.Line2D([], [], color="0.3", ls="--", label="push tolerance (onset 0)"),
    ]
    fig.legend(handles=ax_handles, loc="lower center", ncol=3, fontsize=9)
    fig.suptitle(
        f"{result.model}: push map (paper Fig. 3 setting: 90 % velocity-estimate error, push "
        f"at the COM for {s.push_duration:.0%} of step {s.push_step}, mu = {s.mu:g})"
    )
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    return _save(fig, path)


def robustness_convergence(result: RobustnessResult, path: str | Path) -> Path:
    """Relative distance to the orbit after each stride: the basin runs and the paper push.

    Left: every basin run (colour by size, solid state feedback, dashed observer) until
    it converged, fell (``x``) or ran out of strides; the point at stride ``k`` is the
    distance at its end. Right: the paper's pushed run, its pushed stride shaded. Both on
    a log scale with the convergence threshold dashed.
    """
    s = result.settings
    fig, (ax_b, ax_p) = plt.subplots(1, 2, figsize=_WIDE, layout="constrained")
    colours = {eps: f"C{i}" for i, eps in enumerate(s.epsilons)}
    for run in result.basin_runs:
        d = np.maximum(np.asarray(run.distances, dtype=float), 1e-16)
        k = np.arange(1, d.size + 1)
        style = "-" if run.spec.feedback == "state_feedback" else "--"
        colour = colours[run.spec.eps]
        if d.size:
            ax_b.semilogy(k, d, style, color=colour, lw=0.8, alpha=0.6)
        if run.failure is not None:
            at = d[-1] if d.size else run.spec.eps
            ax_b.plot(d.size + 1, at, "x", color=colour, ms=7, mew=1.5)
    handles = [plt.Line2D([], [], color=colours[eps], label=f"eps {eps:g}") for eps in s.epsilons]
    handles += [
        plt.Line2D([], [], color="0.3", ls="-", label="state feedback"),
        plt.Line2D([], [], color="0.3", ls="--", label="observer"),
        plt.Line2D([], [], color="0.3", marker="x", ls="", label="fell (next stride)"),
    ]
    ax_b.legend(handles=handles, fontsize=8, loc="upper right")
    ax_b.set_title(f"basin runs ({s.n} per size, mode and feedback)")
    paper = result.paper_push
    d = np.maximum(np.asarray(paper.distances, dtype=float), 1e-16)
    pushed = (s.push_step - 1) // result.stride_steps + 1  # the stride holding the step
    ax_p.axvspan(pushed - 1, pushed, color="tab:red", alpha=0.12,
                 label=f"pushed stride (step {s.push_step})")  # fmt: skip
    if d.size:
        label = f"{paper.spec.force[0]:g} N along x for {s.push_duration:.0%} of the step"
        ax_p.semilogy(np.arange(1, d.size + 1), d, ".-", color="k", lw=1.2, label=label)
    if paper.failure is not None:
        fell = f"fell in step {paper.failure['step']} ({paper.failure['error']})"
        ax_p.plot(d.size + 1, d[-1] if d.size else 1.0, "x", color="tab:red", ms=10, mew=2,
                  label=fell)  # fmt: skip
    start = f"{abs(s.velocity_error):.0%} velocity-estimate error"
    ax_p.set_title(f"the paper's push ({start}, observer)")
    ax_p.legend(fontsize=8, loc="upper right")
    for ax in (ax_b, ax_p):
        ax.set_yscale("log")  # also when a run fell before its first stride
        ax.axhline(s.converged, color="k", ls="--", lw=0.8)
        ax.set_xlabel("stride")
        yaw = " (modulo yaw)" if result.modulo_yaw else ""
        ax.set_ylabel(f"relative distance to the orbit{yaw}")
        ax.grid(alpha=0.3, which="both")
    fig.suptitle(
        f"{result.model}: convergence after perturbations and the paper's push "
        f"(converged: {s.converged:g}, mu = {s.mu:g})"
    )
    return _save(fig, path)


def robustness_figures(result: RobustnessResult, folder: str | Path) -> dict[str, Path]:
    """``push_map`` and ``robustness_convergence`` of ``result`` into ``folder``.

    Returns ``{"push_map": path, "convergence": path}`` (``robustness_push_map.png``,
    ``robustness_convergence.png``): the names ``synth robustness`` and ``synth run``
    write.
    """
    folder = Path(folder)
    return {
        "push_map": push_map(result, folder / "robustness_push_map.png"),
        "convergence": robustness_convergence(result, folder / "robustness_convergence.png"),
    }


# ---------------------------------------------------------------------- figs. 4-6 by rows
def _rows(results: Mapping[str, WalkResult], columns: int, height: float = 3.4) -> Any:
    """A figure with one row of ``columns`` axes per walk, ``(fig, axes[row][col])``."""
    return plt.subplots(
        len(results), columns, figsize=(13.0, height * len(results)), layout="constrained",
        squeeze=False,
    )  # fmt: skip


def yaw_roll_portraits(
    results: Mapping[str, WalkResult],
    path: str | Path,
    *,
    steps: int = 50,
    paper_figure: str | None = None,
) -> Path:
    """Fig. 4: torso yaw and roll against their rates over ``steps`` steps, one row per walk.

    The paper's rows: the IMU yaw angles measured (full-state stability) and not
    (stability modulo yaw: the yaw cycle shifted, the robot on a new straight line).
    """
    fig, axes = _rows(results, 2)
    for row, (label, res) in zip(axes, results.items(), strict=True):
        tr = _trace(res)
        sel = tr.step < steps
        for ax, (i, name) in zip(row, ((0, "yaw"), (1, "roll")), strict=True):
            a, da = tr.torso_euler[sel, i] * _RAD2DEG, tr.torso_euler_rate[sel, i] * _RAD2DEG
            ax.plot(a, da, lw=0.6, color="tab:blue")
            ax.plot(a[0], da[0], "o", color="k", ms=5, label="start")
            ax.set_xlabel(f"torso {name} (deg)")
            ax.set_ylabel(f"torso {name} rate (deg/s)")
            ax.set_title(f"{label}: torso {name}, {min(steps, res.steps)} steps")
            ax.grid(alpha=0.3)
            ax.legend(loc="best", fontsize=9)
    fig.suptitle(f"{next(iter(results.values())).model}: torso phase portraits")
    return _save(fig, path, paper_figure)


def estimation_errors(
    results: Mapping[str, WalkResult],
    path: str | Path,
    *,
    model: GeneratedModel,
    steps: int = 5,
    paper_figure: str | None = None,
) -> Path:
    """Fig. 5: position and velocity estimation errors over the first ``steps`` steps.

    One row per walk: left ``q - q_hat`` (rad), right ``dq - dq_hat`` (rad/s), each
    coordinate; the yaw position error e1 is drawn thick, its value at the end of the
    walk (after all its steps) written in the title: without the yaw angles it settles
    at a nonzero constant (Prop. 1.1), with them it vanishes.
    """
    names = list(model.coordinates)
    yaw = names.index("qz") if "qz" in names else None
    fig, axes = _rows(results, 2)
    for row, (label, res) in zip(axes, results.items(), strict=True):
        tr = _trace(res)
        sel = tr.step < steps
        t, n = tr.t[sel], model.n_q
        err = tr.x[sel] - tr.x_hat[sel]
        for ax, block, unit in ((row[0], slice(0, n), "rad"), (row[1], slice(n, None), "rad/s")):
            for i, e in enumerate(err[:, block].T):
                thick = yaw is not None and block.start == 0 and i == yaw
                prefix = "" if block.start == 0 else "d"
                ax.plot(t, e, lw=2.2 if thick else 0.9, label=f"{prefix}{names[i]}"
                        + (" (e1)" if thick else ""))  # fmt: skip
            ax.set_xlabel("time (s)")
            ax.set_ylabel(f"estimation error ({unit})")
            ax.grid(alpha=0.3)
            _impacts(ax, res, float(t[-1]))
            ax.legend(loc="upper right", fontsize=7, ncol=3)
        final = ""
        if yaw is not None:
            e1 = float(res.x_starts[-1, yaw] - res.x_hat_starts[-1, yaw])
            final = f"; e1 after {res.steps} steps {e1:.4g} rad"
        row[0].set_title(f"{label}: positions, first {steps} steps{final}")
        row[1].set_title(f"{label}: velocities, first {steps} steps")
    fig.suptitle(f"{model.name}: estimation errors")
    return _save(fig, path, paper_figure)


def full_state_and_modulo_yaw(
    model: GeneratedModel,
    spec: Any,
    results: Mapping[str, WalkResult],
    path: str | Path,
    *,
    count: int = 10,
    steps: int = 4,
    paper_figure: str | None = None,
) -> Path:
    """Fig. 6: each walk's centre-of-mass top view and its stick strip, one row per walk.

    Left: the COM path and footholds over the whole walk, world y forward and x to the
    right (axes not to scale: a full-state walk returns to the y axis, a modulo-yaw one
    walks along a new straight line). Right: ``count`` side-view snapshots over the
    first ``steps`` steps with the COM path, as :func:`stick_strip`.
    """
    fig, axes = _rows(results, 2, height=4.0)
    for (ax_top, ax_side), (label, res) in zip(axes, results.items(), strict=True):
        tr = _trace(res)
        ax_top.plot(tr.com[:, 1], tr.com[:, 0], lw=1.0, color="tab:blue", label="COM")
        ax_top.plot(tr.feet[:, 1], tr.feet[:, 0], "s", ms=2, color="tab:blue", alpha=0.4,
                    label="footholds")  # fmt: skip
        ax_top.plot(0.0, 0.0, "ko", ms=5, label="start")
        ax_top.set_xlabel("world y, walking direction (m)")
        ax_top.set_ylabel("world x, lateral (m)")
        ax_top.set_title(f"{label}: COM top view, {res.steps} steps (not to scale)")
        ax_top.grid(alpha=0.3)
        ax_top.legend(loc="best", fontsize=8)
        _side_snapshots(ax_side, model, spec, res, count, steps)
        ax_side.set_title(f"{label}: snapshots over the first {min(steps, res.steps)} steps")
    fig.suptitle(f"{model.name}: full-state and modulo-yaw walks")
    return _save(fig, path, paper_figure)


def _side_snapshots(
    ax: Any, model: GeneratedModel, spec: Any, result: WalkResult, count: int, steps: int
) -> None:
    """Side view (world y-z) of ``count`` snapshots at their true positions, COM path."""
    tr = _trace(result)
    last = min(steps, result.steps) - 1
    times = np.linspace(0.0, result.t_starts[last + 1], count)
    idx = [int(np.argmin(np.abs(tr.t - t))) for t in times]
    colours = ("tab:red", "tab:blue", "tab:green", "tab:purple")
    for n, i in enumerate(idx):
        k = int(tr.step[i])
        _, segs = skeleton(model, spec, tr.domain[k], tr.x[i, : model.n_q], tr.feet[k])
        shade = 0.3 + 0.7 * n / max(count - 1, 1)
        for a, b, c in segs:
            colour = "0.25" if c < 0 else colours[c % len(colours)]
            ax.plot([a[1], b[1]], [a[2], b[2]], color=colour, lw=1.6, alpha=shade)
    upto = tr.t <= result.t_starts[last + 1]
    ax.plot(tr.com[upto, 1], tr.com[upto, 2], color="k", lw=0.8, ls="--", label="COM")
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_aspect("equal")
    ax.set_xlabel("world y, walking direction (m)")
    ax.set_ylabel("world z (m)")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", fontsize=8)
