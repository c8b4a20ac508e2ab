"""`drs-smoother report`: one self-contained HTML page of a run (plotly.js inline, no network).

Sections: the summary table (evaluate's figures), errors against time per estimator, the
trajectories (top and side) with the surface's motion, NEES against its chi-square band, the
contact timeline, the run's notes and warnings, each estimate's options (its sidecar). Errors
and NEES need the log's groundtruth.csv; the other sections are drawn without it. A study adds
its error statistics over the trials (`study_section`).
"""
from __future__ import annotations

import html
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .atomic import atomic_open
from .errors import DrsError
from .estimates import Estimate, read_estimate_csv
from .evaluation import (TrajectoryErrors, chi2_band, estimate_errors, euler_zyx, nees_from_std, summarize,
                         summary_rows, trajectory_metrics)
from .lie import quat_wxyz_to_rotation
from .streams import GroundTruth, WalkingLog

DEFAULT_SETTLE_S = 5.0
MAX_POINTS = 4000          # samples drawn per trace (evenly thinned; the page stays responsive)
COLORS = ["#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22"]
PLOT_CONFIG = {"displaylogo": False, "responsive": True, "scrollZoom": True}


@dataclass
class ReportRun:
    """One estimate on the page: its name (the legend's), the estimate, its truth (None without
    groundtruth.csv; in the estimate's own frame), its sidecar record and the warnings about it."""

    name: str
    est: Estimate
    truth: GroundTruth | None
    sidecar: dict | None = None
    warnings: list[str] = field(default_factory=list)
    align: str = "position"          # how its world is aligned to the truth's (evaluation.scoring_case)


def load_runs(log: WalkingLog, log_folder: str | Path, estimate_paths: list[str | Path],
              align: str = "auto") -> list[ReportRun]:
    """Each estimate CSV with its sidecar and its truth (a relative estimate's mapped into its frame), its
    world aligned by `align` (evaluation.scoring_case: "auto", or alignment.KINDS); an error names the estimate."""
    from .provenance import log_fingerprint
    fingerprint = log_fingerprint(log_folder)             # one hash of the log for every estimate
    runs, names = [], set()
    for path in estimate_paths:
        name, k = Path(path).stem, 1
        while name in names:                              # two EST.csv of the same name
            k += 1
            name = f"{Path(path).stem} ({k})"
        names.add(name)
        try:
            runs.append(_load_run(log, log_folder, Path(path), name, fingerprint, align))
        except DrsError as exc:
            raise (exc.within(Path(path).name) if not str(exc).startswith(Path(path).name) else exc) from None
    return runs


def _load_run(log: WalkingLog, log_folder, path: Path, name: str, fingerprint: str, align: str) -> ReportRun:
    from .provenance import estimate_frame, provenance_warnings, read_sidecar
    est = read_estimate_csv(path)
    record, _ = read_sidecar(path)
    truth = log.groundtruth
    frame = estimate_frame(path)
    warnings = provenance_warnings(path, log_folder, est.t, log.imu.t, fingerprint)
    record = _usable_sidecar(record, est, path, warnings)
    if frame is not None and truth is not None and log.surface is None:
        truth = None
        warnings.append("a relative estimate: the log has no surface.csv to map the truth into its frame: "
                        "no errors shown")
    elif frame is not None and truth is not None:
        from .relative import truth_stream_in_relative_frame
        truth = truth_stream_in_relative_frame(log, frame)
        warnings.append(f"a relative estimate: its truth is mapped into its frame (the {frame['foot']} sole "
                        f"at t = {float(frame['t0']):.3f} s)")
    if truth is not None:
        from .evaluation import scoring_case
        est, truth, align, notes = scoring_case(log, est, truth, path, frame is not None, align)
        warnings += [n for n in notes if "left out" in n]          # rows not scored (the alignment is in the summary)
    return ReportRun(name, est, truth, record, warnings, align)


def _usable_sidecar(record: dict | None, est: Estimate, path: Path, warnings: list[str]) -> dict | None:
    """The sidecar's parts the page shows, each checked: its messages a list of lines, its options a mapping,
    its rows those of the CSV (else a warning says what is not shown, or that it may describe another
    estimate)."""
    if record is None:
        return None
    name = path.with_suffix(".json").name
    record = dict(record)
    messages = record.get("messages", [])
    if not (isinstance(messages, list) and all(isinstance(m, str) for m in messages)):
        warnings.append(f"{name}: 'messages' is not a list of lines: the run's notes are not shown")
        record["messages"] = []
    if not isinstance(record.get("options", {}), dict):
        warnings.append(f"{name}: 'options' is not a mapping: the estimator's options are not shown")
        record["options"] = {}
    rows = record.get("rows")
    if rows is not None and rows != len(est.t):
        warnings.append(f"{name} says {rows} rows, {path.name} has {len(est.t)}: it may describe another estimate")
    return record


def _named(run: "ReportRun", f):
    """f(), its one-line error naming the estimate."""
    try:
        return f()
    except DrsError as exc:
        raise exc.within(run.name) from None


def default_settle_s(runs: list[ReportRun]) -> float:
    """The summary's settling time when none is given: 5 s, or half the shortest estimate with a truth."""
    spans = [r.est.t[-1] - r.est.t[0] for r in runs if r.truth is not None]
    return min([DEFAULT_SETTLE_S] + [0.5 * s for s in spans])


def build_report(log: WalkingLog, runs: list[ReportRun], title: str, log_notes: list[str] = (),
                 extra_sections: list[str] = (), settle_s: float = 5.0) -> str:
    """The page's HTML text."""
    from plotly.offline import get_plotlyjs
    errors = {r.name: _named(r, lambda r=r: estimate_errors(r.est, r.truth, align=r.align))
              for r in runs if r.truth is not None}
    body = [f"<h1>{html.escape(title)}</h1>", _overview(log, runs)]
    body += list(extra_sections)
    if runs:
        body.append(_summary_section(runs, errors, settle_s))
        body.append(_errors_section(runs, errors))
    body.append(_trajectory_section(log, runs))
    if runs:
        body.append(_nees_section(runs, errors))
    body.append(_contacts_section(log))
    body.append(_notes_section(runs, log_notes))
    if runs:
        body.append(_options_section(runs))
    return (f"<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'><title>{html.escape(title)}</title>\n"
            f"<script>{_ERROR_TRAP}</script>\n<style>{_STYLE}</style>\n<script>{get_plotlyjs()}</script>\n"
            "</head><body>\n" + "\n".join(body) + f"\n<script>{_DONE_SCRIPT}</script>\n</body></html>\n")


def write_report(path: str | Path, page: str) -> Path:
    """Written whole or not at all."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_open(path, "w", encoding="utf-8") as fh:
        fh.write(page)
    return path


def study_section(curves: dict[str, np.ndarray], t_grid_s: np.ndarray, table_markdown: str) -> str:
    """A study's errors over its trials: per estimator the median |error| (line) and its 10-90 % range
    (band) on the grid; curves: label -> (trials, G, 7) errors (study.CURVES)."""
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots
    rows = [("|velocity error| [m/s]", None), ("|roll error| [deg]", 3), ("|pitch error| [deg]", 4),
            ("|yaw error| [deg]", 5), ("position drift [m]", 6)]
    fig = make_subplots(rows=len(rows), cols=1, shared_xaxes=True, vertical_spacing=0.025)
    for c, (label, x) in enumerate(curves.items()):
        col = COLORS[c % len(COLORS)]
        for k, (_, j) in enumerate(rows):
            y = np.linalg.norm(x[:, :, :3], axis=2) if j is None else np.abs(x[:, :, j])
            ok = np.isfinite(y).any(axis=0)
            lo, med, hi = (np.full(len(t_grid_s), np.nan) for _ in range(3))
            if ok.any():
                lo[ok], med[ok], hi[ok] = np.nanpercentile(y[:, ok], [10, 50, 90], axis=0)
            band_x = np.concatenate([t_grid_s[ok], t_grid_s[ok][::-1]])
            fig.add_trace(go.Scatter(x=band_x, y=np.concatenate([hi[ok], lo[ok][::-1]]), fill="toself",
                                     fillcolor=_rgba(col, 0.15), line={"width": 0}, hoverinfo="skip",
                                     legendgroup=label, showlegend=False), row=k + 1, col=1)
            fig.add_trace(go.Scatter(x=t_grid_s, y=med, name=f"{label} (n={x.shape[0]})", legendgroup=label,
                                     showlegend=k == 0, line={"color": col, "width": 1.4}), row=k + 1, col=1)
    for k, (name, _) in enumerate(rows):
        fig.update_yaxes(title_text=name, type="log", row=k + 1, col=1)
    fig.update_xaxes(title_text="time [s]", row=len(rows), col=1)
    fig.update_layout(height=1100)
    return _section("study", "The study: errors over the trials",
                    "Median |error| over the trials (line) and its 10-90 % range (band), log scale.",
                    _figure(fig, "study") + _markdown_table(table_markdown))


# ---- sections -------------------------------------------------------------------------------------

def _overview(log: WalkingLog, runs: list[ReportRun]) -> str:
    t = log.imu.t
    rate = (len(t) - 1) / (t[-1] - t[0]) if len(t) > 1 else float("nan")
    streams = [name for name, s in (("joints.csv", log.joints), ("feet.csv", log.feet), ("surface.csv", log.surface),
                                    ("foot_velocity.csv", log.foot_velocity), ("aruco.csv", log.aruco),
                                    ("foot_imu.csv", log.foot_imu), ("groundtruth.csv", log.groundtruth))
               if s is not None]
    items = [("log", str(log.folder) if log.folder else "(in memory)"),
             ("span", f"{t[0]:.3f} - {t[-1]:.3f} s ({t[-1] - t[0]:.2f} s), IMU at {rate:.1f} Hz"),
             ("feet", ", ".join(log.foot_names)), ("streams", ", ".join(["imu.csv", "contacts.csv"] + streams)),
             ("estimates", ", ".join(r.name for r in runs) or "none")]
    return "<table class='kv'>" + "".join(f"<tr><th>{k}</th><td>{html.escape(v)}</td></tr>" for k, v in items) + \
        "</table>"


def _summary_section(runs, errors: dict[str, TrajectoryErrors], settle_s: float) -> str:
    if not errors:
        return _section("summary", "Summary", "The log has no groundtruth.csv: no errors to show.", "")
    rows = summary_rows([("rmse_v_m_s", "{:.4f}"), ("rmse_tilt_deg", "{:.3f}")]) + [
            ("roll / pitch RMSE after settling, world-frame error [deg]", ("rmse_roll_deg", "rmse_pitch_deg"), "{:.3f}")
    ] + summary_rows([("rmse_yaw_deg", "{:.3f}"), ("rmse_v_all_m_s", "{:.4f}"), ("rmse_yaw_all_deg", "{:.3f}"),
                      ("final_position_drift_m", "{:.3f}"), ("final_height_error_m", "{:+.3f}"),
                      ("convergence_yaw_s", "{:.2f}")]) + [
            ("mean NEES, rotation + velocity, world frame (6 if consistent)", "mean_nees_6dof", "{:.2f}"),
            ("ATE, aligned [m]", "ate_m", "{:.3f}"),
            ("the estimate's world aligned to the truth's", "alignment", "{}")]
    figures = {}
    for r in runs:
        if r.name in errors:
            err = errors[r.name]
            figures[r.name] = _named(r, lambda r=r, err=err: {
                **summarize(err, settle_s=settle_s, nees_values=nees_from_std(err, r.est)).as_dict(),
                **trajectory_metrics(r.est, r.truth, align=err.alignment)})
    head = "<tr><th></th>" + "".join(f"<th>{html.escape(n)}</th>" for n in figures) + "</tr>"
    lines = []
    for label, key, fmt in rows:
        cells = []
        for f in figures.values():
            vals = [f.get(k) for k in (key if isinstance(key, tuple) else (key,))]
            cells.append(" / ".join("-" if v is None or (not isinstance(v, str) and not np.isfinite(v))
                                    else html.escape(fmt.format(v)) for v in vals))
        lines.append(f"<tr><th>{label}</th>" + "".join(f"<td>{c}</td>" for c in cells) + "</tr>")
    return _section("summary", "Summary", f"Settling time {settle_s:g} s (as `drs-smoother evaluate --settle`).",
                    f"<table class='grid'>{head}{''.join(lines)}</table>")


def _errors_section(runs, errors: dict[str, TrajectoryErrors]) -> str:
    if not errors:
        return ""
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots
    panels = ["|velocity error| [m/s]", "roll error [deg]", "pitch error [deg]", "heading error [deg]",
              "position error [m]"]
    fig = make_subplots(rows=len(panels), cols=1, shared_xaxes=True, vertical_spacing=0.02)
    for c, r in enumerate(runs):
        if r.name not in errors:
            continue
        err = errors[r.name]
        rpy = np.degrees(err.rpy)
        series = [np.linalg.norm(err.dv, axis=1), rpy[:, 0], rpy[:, 1], rpy[:, 2],
                  np.linalg.norm(err.dp_drift, axis=1)]
        i = thin_indices(len(err.t))
        for k, y in enumerate(series):
            fig.add_trace(go.Scatter(x=err.t[i], y=y[i], name=r.name, legendgroup=r.name, showlegend=k == 0,
                                     line={"color": COLORS[c % len(COLORS)], "width": 1.2}), row=k + 1, col=1)
    for k, name in enumerate(panels):
        fig.update_yaxes(title_text=name, row=k + 1, col=1)
    fig.update_xaxes(title_text="time [s]", row=len(panels), col=1)
    fig.update_layout(height=1000)
    return _section("errors", "Errors against time",
                    "Estimate minus truth: roll, pitch and yaw of R_true^T R_est, the velocity error's norm, the "
                    "position's drift since the start. Drag to zoom, double-click to reset, click a legend "
                    "entry to hide an estimator.", _figure(fig, "errors"))


def _trajectory_section(log: WalkingLog, runs) -> str:
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots
    fig = make_subplots(rows=1, cols=2, horizontal_spacing=0.08)

    def add(name, p, color, dash=None, group=None):
        i = thin_indices(len(p))
        for col, (a, b) in enumerate(((0, 1), (0, 2))):
            fig.add_trace(go.Scatter(x=p[i, a], y=p[i, b], name=name, legendgroup=group or name,
                                     showlegend=col == 0, line={"color": color, "width": 1.3, "dash": dash}),
                          row=1, col=col + 1)

    truths = {}
    for r in runs:
        if r.truth is not None:
            truths.setdefault(id(r.truth), ("truth" if r.truth is log.groundtruth else f"truth in {r.name}'s frame",
                                            r.truth))
    if not runs and log.groundtruth is not None:
        truths[0] = ("truth", log.groundtruth)
    for name, gt in truths.values():
        add(name, gt.p_world_base, "#000000", "dot")
    if log.surface is not None:
        add("surface origin", log.surface.p_world_surface, "#7f7f7f", "dash")
    for c, r in enumerate(runs):
        add(r.name, r.est.p_world_base, COLORS[c % len(COLORS)])
    for col, (xl, yl) in enumerate((("x [m]", "top view: y [m]"), ("x [m]", "side view: z [m]"))):
        fig.update_xaxes(title_text=xl, row=1, col=col + 1)
        fig.update_yaxes(title_text=yl, row=1, col=col + 1)
    fig.update_yaxes(scaleanchor="x", scaleratio=1, row=1, col=1)
    fig.update_layout(height=520)
    out = _figure(fig, "trajectories")
    if log.surface is not None:
        s = log.surface
        rpy = np.degrees(euler_zyx(quat_wxyz_to_rotation(s.quat_world_surface_wxyz)))
        sm = make_subplots(rows=2, cols=1, shared_xaxes=True, vertical_spacing=0.06)
        i = thin_indices(len(s.t))
        for k, name in enumerate(("roll", "pitch", "yaw")):
            sm.add_trace(go.Scatter(x=s.t[i], y=rpy[i, k], name=f"surface {name} [deg]",
                                    line={"color": COLORS[k], "width": 1.2}), row=1, col=1)
        for k, name in enumerate("xyz"):
            sm.add_trace(go.Scatter(x=s.t[i], y=s.p_world_surface[i, k] - s.p_world_surface[0, k],
                                    name=f"surface {name} - {name}(t0) [m]",
                                    line={"color": COLORS[k + 3], "width": 1.2}), row=2, col=1)
        sm.update_yaxes(title_text="orientation [deg]", row=1, col=1)
        sm.update_yaxes(title_text="displacement [m]", row=2, col=1)
        sm.update_xaxes(title_text="time [s]", row=2, col=1)
        sm.update_layout(height=480)
        out += "<h3>The surface's motion (surface.csv)</h3>" + _figure(sm, "surface")
    else:
        out += "<p>No surface.csv: the surface's motion is not known to the log.</p>"
    return _section("trajectories", "Trajectories",
                    "The base's position in the world (a relative estimate's in its surface frame), the truth "
                    "dotted, the surface frame's origin dashed.", out)


def _nees_section(runs, errors) -> str:
    import plotly.graph_objects as go
    values = {r.name: (errors[r.name].t, nees_from_std(errors[r.name], r.est)) for r in runs if r.name in errors}
    values = {k: v for k, v in values.items() if v[1] is not None}
    if not values:
        return _section("nees", "NEES", "No estimate with std columns against ground truth: no NEES to show.", "")
    lo, hi = chi2_band(6, 1, 0.95)
    fig = go.Figure()
    t_all = np.concatenate([t for t, _ in values.values()])
    for c, r in enumerate(runs):
        if r.name in values:
            t, n = values[r.name]
            i = thin_indices(len(t))
            fig.add_trace(go.Scatter(x=t[i], y=np.maximum(n[i], 1e-3), name=r.name,
                                     line={"color": COLORS[c % len(COLORS)], "width": 1.0}))
    for y, name in ((lo, "chi-square(6) 2.5 %"), (hi, "chi-square(6) 97.5 %")):
        fig.add_trace(go.Scatter(x=[t_all.min(), t_all.max()], y=[y, y], name=name, legendgroup="band",
                                 line={"color": "#000000", "dash": "dash", "width": 1}))
    fig.update_yaxes(type="log", title_text="NEES (rotation + velocity, 6 DOF)")
    fig.update_xaxes(title_text="time [s]")
    fig.update_layout(height=420)
    return _section("nees", "NEES against its chi-square band",
                    "Normalised estimation error squared of the rotation and velocity errors over the std "
                    "columns (diagonal): a consistent estimator stays inside the dashed 95 % band most of the time.",
                    _figure(fig, "nees"))


def _contacts_section(log: WalkingLog) -> str:
    import plotly.graph_objects as go
    fig = go.Figure()
    c = log.contacts
    for k, foot in enumerate(log.foot_names):
        flag = c.in_contact[:, k].astype(int)
        edges = np.flatnonzero(np.diff(np.concatenate([[0], flag, [0]])))
        xs, ys = [], []
        for a, b in zip(edges[::2], edges[1::2]):
            xs += [float(c.t[a]), float(c.t[min(b, len(c.t) - 1)]), None]
            ys += [k, k, None]
        fig.add_trace(go.Scatter(x=xs, y=ys, mode="lines", name=foot,
                                 line={"color": COLORS[k % len(COLORS)], "width": 14}))
    fig.update_yaxes(tickvals=list(range(len(log.foot_names))), ticktext=list(log.foot_names),
                     range=[-0.7, len(log.foot_names) - 0.3])
    fig.update_xaxes(title_text="time [s]")
    fig.update_layout(height=140 + 50 * len(log.foot_names))
    return _section("contacts", "Contact timeline", "contacts.csv: a bar while the foot is on the ground.",
                    _figure(fig, "contacts"))


def _notes_section(runs, log_notes) -> str:
    parts = []
    if log_notes:
        parts.append("<h3>The log</h3><ul>" + "".join(f"<li>{html.escape(n)}</li>" for n in log_notes) + "</ul>")
    for r in runs:
        said = [str(m) for m in (r.sidecar or {}).get("messages", [])] + [f"warning: {w}" for w in r.warnings]
        if said:
            parts.append(f"<h3>{html.escape(r.name)}</h3><ul>" +
                         "".join(f"<li class='{'warn' if m.startswith('warning') else 'note'}'>{html.escape(m)}</li>"
                                 for m in said) + "</ul>")
    return _section("notes", "Notes and warnings", "What the log's checks and each run said (the estimate's sidecar).",
                    "".join(parts) or "<p>None.</p>")


def _options_section(runs) -> str:
    parts = []
    for r in runs:
        rec = r.sidecar
        if rec is None:
            parts.append(f"<h3>{html.escape(r.name)}</h3><p>No usable sidecar (EST.json; see the notes): its options "
                         "are not known.</p>")
            continue
        opts = rec.get("options") if isinstance(rec.get("options"), dict) else {}
        items = [("estimator", rec.get("estimator")), ("drs-smoother", rec.get("drs_smoother")),
                 ("source log", rec.get("log")), ("rows", rec.get("rows"))]
        items += [(k, json.dumps(v) if isinstance(v, (dict, list)) else v) for k, v in sorted(opts.items())
                  if v is not None and v is not False]
        parts.append(f"<h3>{html.escape(r.name)}</h3><table class='kv'>" +
                     "".join(f"<tr><th>{html.escape(str(k))}</th><td>{html.escape(str(v))}</td></tr>"
                             for k, v in items) + "</table>")
    return _section("options", "Estimator options", "From each estimate's sidecar (the command's flags).",
                    "".join(parts))


# ---- helpers --------------------------------------------------------------------------------------

def thin_indices(n: int, max_points: int = MAX_POINTS) -> np.ndarray:
    """At most max_points evenly spaced indices of n samples, the first and the last included."""
    if n <= max_points:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, max_points).round().astype(int))


def _figure(fig, div_id: str) -> str:
    import plotly.io as pio
    fig.update_layout(margin={"l": 70, "r": 20, "t": 40, "b": 40}, template="plotly_white",
                      legend={"orientation": "h", "y": 1.02, "yanchor": "bottom"})
    return pio.to_html(fig, full_html=False, include_plotlyjs=False, div_id=div_id, config=PLOT_CONFIG)


def _section(anchor: str, title: str, caption: str, content: str) -> str:
    return (f"<section id='sec-{anchor}'><h2>{html.escape(title)}</h2>"
            + (f"<p class='caption'>{_inline_code(caption)}</p>" if caption else "") + content + "</section>")


def _inline_code(text: str) -> str:
    parts = html.escape(text).split("`")
    return "".join(f"<code>{p}</code>" if k % 2 else p for k, p in enumerate(parts))


def _markdown_table(md: str) -> str:
    """A Markdown pipe table (study.markdown_table) as HTML."""
    lines = [ln.strip().strip("|").split("|") for ln in md.strip().splitlines() if ln.strip()]
    if len(lines) < 2:
        return ""
    head, rows = lines[0], lines[2:]
    return ("<table class='grid'><tr>" + "".join(f"<th>{html.escape(c.strip())}</th>" for c in head) + "</tr>" +
            "".join("<tr>" + "".join(f"<td>{html.escape(c.strip())}</td>" for c in r) + "</tr>" for r in rows) +
            "</table>")


def _rgba(hex_color: str, alpha: float) -> str:
    r, g, b = (int(hex_color[k:k + 2], 16) for k in (1, 3, 5))
    return f"rgba({r},{g},{b},{alpha})"


# Errors in the page are kept (and shown) so that a test, or a user, sees them.
_ERROR_TRAP = """window.__reportErrors = [];
window.addEventListener('error', function (e) { window.__reportErrors.push(String(e.message || e)); });
window.addEventListener('unhandledrejection', function (e) { window.__reportErrors.push('unhandled rejection: ' +
  String(e.reason)); });
(function () { var ce = console.error; console.error = function () {
  window.__reportErrors.push(Array.prototype.join.call(arguments, ' ')); return ce.apply(console, arguments); }; })();"""
_DONE_SCRIPT = """window.addEventListener('load', function () {
  var plots = document.querySelectorAll('.js-plotly-plot');
  var drawn = 0, traces = 0;
  plots.forEach(function (p) { var n = p.querySelectorAll('g.trace').length; traces += n; if (n > 0) drawn += 1; });
  document.body.setAttribute('data-plots', String(plots.length));
  document.body.setAttribute('data-plots-drawn', String(drawn));
  document.body.setAttribute('data-traces', String(traces));
  document.body.setAttribute('data-errors', JSON.stringify(window.__reportErrors));
  if (window.__reportErrors.length) { var d = document.createElement('pre'); d.className = 'page-errors';
    d.textContent = 'errors on this page: ' + window.__reportErrors.join('\\n'); document.body.prepend(d); }
});"""
_STYLE = """body { font-family: system-ui, sans-serif; margin: 1.5em auto; max-width: 1200px; color: #222; }
h1 { font-size: 1.5em; } h2 { border-bottom: 1px solid #ccc; margin-top: 1.6em; } h3 { font-size: 1.05em; }
table { border-collapse: collapse; margin: 0.5em 0; font-size: 0.9em; }
th, td { padding: 3px 10px; text-align: left; vertical-align: top; }
table.grid td, table.grid th { border: 1px solid #ddd; } table.grid td { text-align: right; }
table.kv th { color: #555; font-weight: 600; } .caption { color: #555; }
li.warn { color: #a40000; } .page-errors { color: #a40000; background: #fee; padding: 0.5em; }"""
