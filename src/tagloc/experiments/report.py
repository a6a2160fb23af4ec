"""``report.md`` and the figures of an experiment directory (see :mod:`tagloc.experiments.experiment`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tagloc.atomic import write_text_atomic
from tagloc.experiments.faults import BAR_GOAL_RATE, BAR_RECOVER_S, FAULT_AT
from tagloc.experiments.metrics import DISSERTATION, gain

#: Dissertation table → (AMCL-only scenario, markers scenario, our policy).
TABLES = {
    "tracking": ("Table 6.1, position tracking", "S1", "S2", "S2+"),
    "global": ("Table 6.2, global localization", "S3", "S4", "S4+"),
}
SETUP_NOTE = (
    "Differences from the dissertation's setup: our own 2D simulator of a reconstructed CeDRI floor plan "
    "(not V-REP), with sensor noise (UST-10LX σ 15 mm, Magni-class odometry) where V-REP had none; "
    "ceiling markers are AprilTag 36h11 detected by OpenCV (not ar_track_alvar); the robot drives closed "
    "loop with pure pursuit (not move_base); localization runs on {map}; figures are means over {seeds} "
    "seed(s) (max: worst seed), the dissertation ran each route once."
)


def _f(v, unit: str = "m", digits: int = 3) -> str:
    return "–" if v is None else f"{v:.{digits}f}{unit}"


def _times(values) -> str:
    return ", ".join("never" if v is None else f"{v:.1f} s" for v in values)


def _map_name(setup: dict) -> str:
    if setup["map"] == "gt":
        return "the world's ground-truth map (not built from the robot's sensors)"
    q = setup.get("map_quality")
    if setup["map"] == "slam" and q:
        return (
            f"the map built from the robot's own sensors ({q['source']}), in the marker frame: "
            f"marker 0 {_f(q['marker0_offset_m'])} from the origin, sighted markers "
            f"{_f(q['alignment_rms_m'])} RMS over {q['markers_sighted']} markers, walls {_f(q['wall_rms_m'])} RMS "
            "from the true walls"
        )
    return setup["map"]


def _table(summary: list[dict], kind: str, seeds: int, map_name: str) -> list[str]:
    title, base, diss, ours = TABLES[kind]
    by = {(s["scenario"], s["route"]): s for s in summary}
    routes = sorted({s["route"] for s in summary if s["scenario"] in (base, diss, ours)})
    if not routes:
        return []
    lines = [
        f"### {title}: {base} (AMCL) vs {diss} (AMCL + markers, dissertation policy) vs {ours} (ours)",
        "",
        "| route | | min | max | mean ± std | RMSE | p95 | heading | goal | first fix | Gain |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in routes:
        for name in (base, diss, ours):
            s = by.get((name, r))
            if s is None:
                continue
            g = gain(by[(base, r)]["err_mean_m"], s["err_mean_m"]) if name != base and (base, r) in by else None
            mean = "–" if s["err_mean_m"] is None else f"{s['err_mean_m']:.3f} ± {s['err_mean_std_m']:.3f} m"
            lines.append(
                f"| {r} | {name} | {_f(s['err_min_m'])} | {_f(s['err_max_m'])} | {mean} | {_f(s['err_rmse_m'])} "
                f"| {_f(s['err_p95_m'])} | {_f(s['heading_err_mean_deg'], '°', 2)} | {s['goal_reached']:.0%} "
                f"| {_f(s['first_fix_s'], ' s', 1)} | {'–' if g is None else f'{g:.1f} %'} |"
            )
        (dmin_a, dmax_a, dmean_a), (dmin_m, dmax_m, dmean_m) = DISSERTATION[kind][r]
        lines.append(
            f"| {r} | dissertation AMCL → markers | {dmin_a:.2f} → {dmin_m:.2f} m | {dmax_a:.2f} → {dmax_m:.2f} m "
            f"| {dmean_a:.2f} → {dmean_m:.2f} m | | | | | | {gain(dmean_a, dmean_m):.1f} % |"
        )
    lines += ["", SETUP_NOTE.format(map=map_name, seeds=seeds), ""]
    return lines


def _extensions(summary: list[dict], runs: list[dict]) -> list[str]:
    names = sorted({s["scenario"] for s in summary if s["scenario"].startswith("E")})
    if not names:
        return []
    lines = [
        "### Extensions (each against its AMCL-only twin)",
        "",
        "| scenario | route | mean | max | goal | corrections | rejected | notes |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for s in summary:
        if s["scenario"] not in names:
            continue
        rs = [r for r in runs if r["scenario"] == s["scenario"] and r["route"] == s["route"]]
        notes = []
        rec = [r["recovered_after_fix_s"] for r in rs if "recovered_after_fix_s" in r and r["scenario"] == "E2"]
        if rec:
            notes.append("back < 0.1 m after first fix: " + _times(rec))
        rec_all = [r["recovered_after_s"] for r in rs if "recovered_after_s" in r and "E2-amcl" == r["scenario"]]
        if rec_all:
            notes.append("back < 0.1 m after teleport: " + _times(rec_all))
        flagged = [r.get("misplaced_marker_flagged") for r in rs if "misplaced_marker_flagged" in r]
        if flagged and s["scenario"] == "E3":
            applied = [r["misplaced_marker_fixes_applied"] for r in rs]
            notes.append(f"marker {rs[0]['misplaced_marker']} flagged in {sum(flagged)}/{len(flagged)} runs, "
                         f"its fixes applied {applied}")
        lines.append(
            f"| {s['scenario']} | {s['route']} | {_f(s['err_mean_m'])} | {_f(s['err_max_m'])} "
            f"| {s['goal_reached']:.0%} | {_f(s['corrections_accepted'], '', 1)} "
            f"| {_f(s['corrections_rejected'], '', 1)} | {'; '.join(notes)} |"
        )
    return lines + [""]


def _faults(results: dict) -> list[str]:
    faults = results.get("faults") or {}
    if not faults:
        return []
    lines = [
        "### Fault matrix (each against its AMCL-only twin, worst over all routes and seeds)",
        "",
        f"The fault starts {FAULT_AT:.0f} s into the run. Recovered: the error back below 0.1 m for good, from the "
        "fault's end and from the first fix applied after it. The bar (with markers): every run back within "
        f"{BAR_RECOVER_S:.0f} s of that fix and the goal in ≥ {BAR_GOAL_RATE:.0%} of the runs.",
        "",
        "| scenario | fault | runs | max error | recovered after | after the next fix | goal | bar |",
        "|---|---|---|---|---|---|---|---|",
    ]
    never = lambda v: "never" if v is None else f"{v:.2f} s"  # noqa: E731
    for name, f in faults.items():
        fix = never(f["recovered_after_fix_s"]) if "recovered_after_fix_s" in f else "–"
        bar = ("met" if f["meets_bar"] else "**not met**") if "meets_bar" in f else "–"
        lines.append(f"| {name} | {f['fault']} | {f['runs']} | {_f(f['max_err_m'])} | {never(f['recovered_after_s'])} "
                     f"| {fix} | {f['goal_rate']:.0%} | {bar} |")
    return lines + [""]


def _marker_metric(summary: list[dict]) -> list[str]:
    rows = [s for s in summary if s.get("marker_vs_amcl_err_mean_m") is not None]
    if not rows:
        return []
    lines = [
        "### The dissertation's real-robot metric (Tables 6.3/6.4): estimate vs marker fix at update instants",
        "",
        "AMCL-only runs compare the estimate with the marker fix at each waypoint; marker runs compare the "
        "estimate just before each applied correction with the fix.",
        "",
        "| scenario | route | mean distance to the marker fix |",
        "|---|---|---|",
    ]
    lines += [f"| {s['scenario']} | {s['route']} | {_f(s['marker_vs_amcl_err_mean_m'])} |" for s in rows]
    return lines + [""]


def write_report(results: dict, out: str | Path) -> Path:
    """Write ``report.md`` and ``figures/`` for ``results`` (the content of results.json) under ``out``."""
    from tagloc.experiments.plots import draw_error_curves, draw_run
    from tagloc.experiments.runner import cedri_world

    out = Path(out)
    summary, runs, setup = results["summary"], results["runs"], results["setup"]
    world = cedri_world()
    figures = []
    for rec in runs:
        if rec["seed"] != 0:
            continue
        key = f"{rec['scenario']}_r{rec['route']}_s0"
        path = out / "traces" / f"{key}.npz"
        if not path.exists():
            continue
        with np.load(path) as z:
            traces = {k: z[k] for k in z.files}
        fig = out / "figures" / f"{key}.png"
        draw_run(world, traces, f"{rec['scenario']}, route {rec['route']}, seed 0: mean error "
                 f"{_f(rec['err_mean_m'])}, max {_f(rec['err_max_m'])}", fig)
        figures.append(fig)
    for route in setup["routes"]:
        curves = []
        for rec in runs:
            if rec["route"] != route or rec["seed"] != 0:
                continue
            path = out / "traces" / f"{rec['scenario']}_r{route}_s0.npz"
            if path.exists():
                with np.load(path) as z:
                    err = np.hypot(*(z["est"][:, :2] - z["gt"][:, :2]).T)
                    curves.append((rec["scenario"], z["distance"], np.maximum(err, 1e-4)))
        if curves:
            fig = out / "figures" / f"error_route{route}.png"
            draw_error_curves(curves, f"Route {route}, seed 0: position error over distance", fig)
            figures.append(fig)
    lines = [
        "# tagloc experiment report",
        "",
        f"Scenarios {', '.join(s['name'] for s in setup['scenarios'])} on routes "
        f"{', '.join(map(str, setup['routes']))}, {setup['seeds']} seed(s), driving from the "
        f"{'estimate (closed loop)' if setup['steer_from'] == 'estimate' else 'ground truth (open loop)'}"
        f" with {'the navigation stack' if setup['drive'] == 'nav' else 'pure pursuit on the waypoint graph'}, "
        f"map: {_map_name(setup)}.",
        "",
    ]
    if results.get("interrupted"):
        lines += ["**Interrupted**: only the finished runs are included.", ""]
    map_name = _map_name(setup)
    for kind in TABLES:
        lines += _table(summary, kind, setup["seeds"], map_name)
    lines += _extensions(summary, runs)
    lines += _faults(results)
    lines += _marker_metric(summary)
    lines += ["### Figures", ""] + [f"- `{f.relative_to(out)}`" for f in figures] + [""]
    path = out / "report.md"
    write_text_atomic(path, "\n".join(lines))
    return path
