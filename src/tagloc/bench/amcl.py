"""Replay of the shared hallway log and the peer harness's scoring, for ``tagloc bench amcl``.

This reproduces ``shared/bench/peer_nav2_amcl.py`` (read for its rules; nothing is imported
from it): every scan of the log is one filter update, with the odometry pose of that scan;
the estimate after each update is scored against the ground-truth pose of the scan.

Initial conditions as the peer's:

* ``tracking``: ``reset(gt_poses[0], diag(0.1², 0.1², 0.1²))``, a fixed particle count
  (``min_particles = max_particles = N``) and recovery off (``recovery_alpha_* = 0``).
* ``global``: :meth:`Amcl.global_localization` (uniform over the free cells: the peer has no
  uniform init and uses a Gaussian over the whole map instead), KLD between
  ``min(500, N)`` and ``N`` particles, recovery on with the ROS defaults (0.001, 0.1).

Both: ``update_min_d = update_min_a = 0`` and ``resample_interval = 1``, because the peer
updates and resamples on every scan of the (already 0.2 m / 0.2 rad gated) log. The laser
pose, ``range_min`` and ``range_max`` come from the log; ``inf`` ranges are max-range
readings. ``max_beams`` is ``laser_max_beams`` (60 → 61 beams of 1081, as the peer).

Tuned away from the ROS 1 defaults (:data:`BENCH_PARAMS`, for every model and mode):
``laser_likelihood_surface = True`` (the hallway map is drawn with solid walls, see
:mod:`tagloc.models.likelihood`), ``odom_model_type = "diff-corrected"`` with
``odom_alpha1..4 = 0.08`` (real, moderate motion noise: about 5.7 cm and 3.2° per 0.2 m
step; ROS's ``diff`` with 0.2 gives under 1 cm, too little for global localisation to climb
to the true pose). Everything else is ROS's default unless ``params`` overrides it; the JSON
records the full parameter set of every configuration.

The timed interval is one :meth:`Amcl.update` plus :meth:`Amcl.estimate` (motion, sensor,
resampling, clustering), measured with ``time.perf_counter``; the numba kernels are compiled
and warmed up before the first timed run.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import platform
import time
from pathlib import Path

import numpy as np

from tagloc.errors import ConfigError, FormatError, InputError
from tagloc.filters.amcl import Amcl, AmclConfig
from tagloc.localizer import preset_path
from tagloc.maps import OccupancyGrid
from tagloc.yamlio import read_yaml

MODES = ("tracking", "global")
TRACKING_SIGMA = (0.1, 0.1, 0.1)
CONVERGE_TOL_M = 0.3
WINDOW = 40
GLOBAL_MIN_PARTICLES = 500
#: The tuned parameters, from ``tagloc/data/localizer/hallway_bench.yaml``.
BENCH_PARAMS = read_yaml(preset_path("hallway_bench"), "bench parameters")
_LOG_KEYS = ("map", "resolution", "origin", "gt_poses", "odom_poses", "scans", "beam_angles", "range_max",
             "range_min", "laser_pose")


def load_log(path: str | Path) -> dict:
    """Load the hallway log (``.npz``, see ``shared/bench/README.md``) and check its keys/shapes."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            log = {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise InputError(f"{path}: log not found") from None
    except (OSError, ValueError) as exc:
        raise FormatError(f"{path}: not a readable .npz log: {exc}") from None
    missing = [k for k in _LOG_KEYS if k not in log]
    if missing:
        raise FormatError(f"{path}: log lacks key(s) {', '.join(missing)}")
    k, b = log["scans"].shape if log["scans"].ndim == 2 else (None, None)
    if k is None or log["gt_poses"].shape != (k, 3) or log["odom_poses"].shape != (k, 3) or log[
            "beam_angles"].shape != (b,):
        raise FormatError(f"{path}: scans {log['scans'].shape}, gt_poses {log['gt_poses'].shape}, odom_poses "
                          f"{log['odom_poses'].shape} and beam_angles {log['beam_angles'].shape} do not agree")
    log["meta"] = json.loads(str(log["meta"])) if "meta" in log else {}
    log["path"] = str(path)
    return log


def log_grid(log: dict) -> OccupancyGrid:
    """The log's map as an :class:`OccupancyGrid` (its origin is the corner of cell (0, 0))."""
    ox, oy = (float(v) for v in log["origin"][:2])
    return OccupancyGrid(log["map"], float(log["resolution"]), (ox, oy, 0.0))


def bench_config(mode: str, model: str, particles: int, max_beams: int, params: dict | None = None) -> AmclConfig:
    """The :class:`AmclConfig` of one benchmark configuration (see the module docstring)."""
    if mode not in MODES:
        raise InputError(f"mode {mode!r} is not one of {', '.join(MODES)}")
    values = dict(BENCH_PARAMS, laser_model_type=model, laser_max_beams=max_beams, max_particles=particles,
                  update_min_d=0.0, update_min_a=0.0, resample_interval=1)
    if mode == "tracking":
        values.update(min_particles=particles, recovery_alpha_slow=0.0, recovery_alpha_fast=0.0)
    else:
        values.update(min_particles=min(GLOBAL_MIN_PARTICLES, particles))
    params = dict(params or {})
    unknown = sorted(set(params) - {f.name for f in dataclasses.fields(AmclConfig)})
    if unknown:
        raise ConfigError(f"unknown AmclConfig parameter(s) {', '.join(unknown)}")
    values.update(params)
    return AmclConfig(**values)


def make_filter(log: dict, cfg: AmclConfig, seed: int, grid: OccupancyGrid | None = None) -> Amcl:
    """A filter on the log's map, laser and range limits, seeded with ``seed``."""
    return Amcl(cfg, grid if grid is not None else log_grid(log), log["beam_angles"],
                tuple(float(v) for v in log["laser_pose"]), rng=np.random.default_rng(seed),
                range_min=float(log["range_min"]), range_max=float(log["range_max"]))


def replay(log: dict, cfg: AmclConfig, mode: str, seed: int, max_updates: int | None = None,
           grid: OccupancyGrid | None = None) -> dict:
    """Run one filter over the log's first ``max_updates`` scans (all by default).

    Returns
    -------
    dict with ``dt`` (K,) seconds per update, ``est`` (K, 3) base_link in map after each
    update, ``cov_xy`` (K,) trace of the xy covariance, ``n_particles`` (K,).
    """
    f = make_filter(log, cfg, seed, grid)
    if mode == "tracking":
        f.reset(log["gt_poses"][0], np.diag(np.square(TRACKING_SIGMA)))
    else:
        f.global_localization()
    scans, odom = log["scans"], log["odom_poses"]
    k_total = len(scans) if max_updates is None else min(max_updates, len(scans))
    dt = np.empty(k_total)
    est = np.empty((k_total, 3))
    cov_xy = np.empty(k_total)
    n_particles = np.empty(k_total, dtype=np.int64)
    clock = time.perf_counter
    for k in range(k_total):
        t0 = clock()
        updated = f.update(odom[k], scans[k])
        e = f.estimate()
        dt[k] = clock() - t0
        if not updated:
            raise RuntimeError(f"scan {k} did not update the filter although the gates are 0")
        est[k] = e.pose
        cov_xy[k] = e.cov[0, 0] + e.cov[1, 1]
        n_particles[k] = f.particles.shape[0]
    return dict(dt=dt, est=est, cov_xy=cov_xy, n_particles=n_particles)


def _wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def score_run(log: dict, run: dict, n_updates_total: int, tol: float = CONVERGE_TOL_M, window: int = WINDOW) -> dict:
    """Score one run exactly as the peer harness does.

    Translational error per update against ``gt_poses``; "second half" = updates at or
    beyond half the route length (by ground-truth distance), defined only for a full-route
    run; ``converged`` = error < ``tol`` over the whole second half; ``settled_at_*`` = the
    first update (and its route distance) after which the error stays < ``tol``.
    """
    gt = log["gt_poses"]
    dist_all = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(gt[:, 0]), np.diff(gt[:, 1])))])
    k = len(run["dt"])
    gt, dist = gt[:k], dist_all[:k]
    est = np.asarray(run["est"])
    err = np.hypot(est[:, 0] - gt[:, 0], est[:, 1] - gt[:, 1])
    head = np.degrees(np.abs(_wrap(est[:, 2] - gt[:, 2])))
    full = k == n_updates_total
    second = dist >= 0.5 * dist_all[-1]
    bad = np.nonzero(err >= tol)[0]
    settle = 0 if bad.size == 0 else int(bad[-1] + 1)

    def half(fn, a):
        return float(fn(a[second])) if full else None

    def tstats(d):
        d = np.asarray(d) * 1e3
        return dict(median=float(np.median(d)), p95=float(np.percentile(d, 95)), mean=float(d.mean()),
                    min=float(d.min()), max=float(d.max()), n=int(d.size))

    cov = run.get("cov_xy")
    return dict(
        updates=k, full_route=bool(full),
        time_ms=tstats(run["dt"]), time_ms_window=tstats(run["dt"][:window]),
        update_total_s=float(np.sum(run["dt"])),
        err_m=dict(mean=float(err.mean()), median=float(np.median(err)), max=float(err.max()), final=float(err[-1]),
                   second_half_mean=half(np.mean, err), second_half_max=half(np.max, err)),
        heading_err_deg=dict(mean_abs=float(head.mean()), max_abs=float(head.max()),
                             second_half_mean_abs=half(np.mean, head)),
        converged=(bool(err[second].max() < tol) if full else None),
        settled_at_update=(settle if settle < k else None),
        settled_at_distance_m=(float(dist[settle]) if settle < k else None),
        final_cov_xy_trace=(float(cov[-1]) if cov is not None else None),
    )


def aggregate(runs: list[dict]) -> list[dict]:
    """Per-configuration summary with the peer's keys (``converged`` counts, ``time_*_min``)."""
    groups: dict[tuple, list[dict]] = {}
    for r in runs:
        groups.setdefault((r["model"], r["mode"], r["particles"], r["max_beams"], r["updates"]), []).append(r)
    out = []
    for (model, mode, n, b, k), rs in groups.items():
        conv = [r["converged"] for r in rs]
        settled = [r["settled_at_distance_m"] for r in rs]
        out.append(dict(
            model=model, mode=mode, particles=n, max_beams=b, beams_used=rs[0]["beams_used"], updates=k,
            full_route=rs[0]["full_route"], repeats=len(rs),
            time_med_ms_min=min(r["time_ms"]["median"] for r in rs),
            time_med_ms_median=float(np.median([r["time_ms"]["median"] for r in rs])),
            time_p95_ms_min=min(r["time_ms"]["p95"] for r in rs),
            time_p95_ms_median=float(np.median([r["time_ms"]["p95"] for r in rs])),
            window_time_med_ms_min=min(r["time_ms_window"]["median"] for r in rs),
            err_mean_m=float(np.mean([r["err_m"]["mean"] for r in rs])),
            err_max_m=max(r["err_m"]["max"] for r in rs),
            err_second_half_mean_m=(float(np.mean([r["err_m"]["second_half_mean"] for r in rs]))
                                    if rs[0]["full_route"] else None),
            heading_err_mean_deg=float(np.mean([r["heading_err_deg"]["mean_abs"] for r in rs])),
            converged=(None if conv[0] is None else int(sum(conv))),
            settled_at_distance_m=settled,
            settled_median_m=_median_settled(settled),
            particles_final_median=float(np.median([r["particles_final"] for r in rs])),
        ))
    return out


def _median_settled(settled):
    """Median settling distance over repeats, counting a never-settled repeat as infinite."""
    values = [math.inf if s is None else s for s in settled]
    m = float(np.median(values))
    return None if math.isinf(m) else m


def _environment() -> dict:
    import numba

    env = dict(python=platform.python_version(), platform=platform.platform(), numpy=np.__version__,
               numba=numba.__version__, cpu_count=os.cpu_count())
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    env["cpu"] = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return env


def warm_up(log: dict, models, grid: OccupancyGrid) -> None:
    """Compile every kernel the runs use (numba caches them on disk) before timing."""
    for model in models:
        for mode in MODES:
            cfg = bench_config(mode, model, 50, 10)
            replay(log, cfg, mode, seed=0, max_updates=3, grid=grid)


def run_benchmark(log_path, models=("likelihood_field",), particles=(500, 2000, 5000, 10000), beams=(60, 180),
                  modes=MODES, repeats: int = 1, max_updates: int | None = None, params: dict | None = None,
                  progress=None) -> dict:
    """Run every (model, mode, N, beams) configuration ``repeats`` times (seeds 1..R).

    Parameters
    ----------
    log_path : path of ``hallway_log.npz``.
    params : dict, optional
        AmclConfig overrides applied to every configuration (after the bench settings).
    progress : callable, optional
        Called with a one-line description after each run.

    Returns
    -------
    dict with ``harness``, ``environment``, ``log``, ``params``, ``runs``, ``summary``.
    """
    if repeats < 1:
        raise InputError(f"repeats={repeats} must be >= 1")
    if max_updates is not None and max_updates < 1:
        raise InputError(f"max_updates={max_updates} must be >= 1")
    for m in modes:
        if m not in MODES:
            raise InputError(f"mode {m!r} is not one of {', '.join(MODES)}")
    log = load_log(log_path)
    grid = log_grid(log)
    configs = {}
    for model in models:
        for mode in modes:
            for n in particles:
                for b in beams:
                    configs[(model, mode, n, b)] = bench_config(mode, model, n, b, params)
    t_start = time.perf_counter()
    load0 = os.getloadavg()
    warm_up(log, models, grid)
    n_total = len(log["scans"])
    runs = []
    for rep in range(repeats):
        seed = rep + 1
        for (model, mode, n, b), cfg in configs.items():
            t0 = time.perf_counter()
            res = replay(log, cfg, mode, seed, max_updates, grid)
            sc = score_run(log, res, n_total)
            used = len(range(0, log["scans"].shape[1], max(1, (log["scans"].shape[1] - 1) // (b - 1))))
            rec = dict(model=model, mode=mode, particles=n, max_beams=b, beams_used=used, repeat=rep, seed=seed, **sc,
                       particles_final=int(res["n_particles"][-1]), wall_s=time.perf_counter() - t0)
            runs.append(rec)
            if progress is not None:
                conv = "-" if sc["converged"] is None else ("yes" if sc["converged"] else "NO")
                progress(f"[{rep}] {model} {mode:<8} N={n:<5} beams={b:<3} med={sc['time_ms']['median']:.3f} ms "
                         f"err mean={sc['err_m']['mean']:.3f} m conv={conv}")
    load1 = os.getloadavg()
    return dict(
        harness=dict(tool="tagloc bench amcl", repeats=repeats, seeds=list(range(1, repeats + 1)),
                     max_updates=max_updates, window_updates=WINDOW, converge_tol_m=CONVERGE_TOL_M,
                     converge_rule="error < tol for every update in the last 50 % of the route "
                                   "(by ground-truth distance)",
                     timing="time.perf_counter() around Amcl.update() + Amcl.estimate(); kernels warmed up first",
                     started=time.strftime("%Y-%m-%dT%H:%M:%S%z"), wall_s=time.perf_counter() - t_start,
                     loadavg_before=load0, loadavg_after=load1),
        environment=_environment(),
        log=dict(path=str(log_path), n_scans=n_total, n_beams=int(log["scans"].shape[1]),
                 route_length_m=log["meta"].get("route_length_m")),
        params={f"{m}/{mode}/N{n}/B{b}": dataclasses.asdict(c) for (m, mode, n, b), c in configs.items()},
        bench_params=BENCH_PARAMS,
        param_overrides=params or {},
        runs=runs,
        summary=aggregate(runs),
    )


def format_table(summary: list[dict], peer: list[dict] | None = None) -> str:
    """A text table of ``summary``; with ``peer`` summary records, the peer's figures and ratios.

    Ratios are ours / peer's (time and error); rows are matched on mode, particles, max_beams.
    """
    hdr = (f"{'model':<22}{'mode':<9}{'N':>6}{'beams':>10}{'upd':>5}{'med ms':>9}{'p95 ms':>9}"
           f"{'err mean':>10}{'err max':>9}{'2nd-half':>9}{'hdg deg':>8}{'conv':>6}  settled@m")
    if peer is not None:
        hdr += f"  | {'peer med':>9}{'ratio':>7}{'peer err':>9}{'ratio':>7}{'peer conv':>10}"
    lines = [hdr, "-" * len(hdr)]
    index = {(p["mode"], p["particles"], p["max_beams"]): p for p in (peer or [])}
    for s in summary:
        reps = s["repeats"]
        conv = "n/a" if s["converged"] is None else f"{s['converged']}/{reps}"
        half = "n/a" if s["err_second_half_mean_m"] is None else f"{s['err_second_half_mean_m']:.3f}"
        settled = ",".join("-" if d is None else f"{d:.1f}" for d in s["settled_at_distance_m"])
        star = "" if reps == 1 else "*"
        line = (f"{s['model']:<22}{s['mode']:<9}{s['particles']:>6}{s['max_beams']:>6}({s['beams_used']:>3})"
                f"{s['updates']:>5}{s['time_med_ms_min']:>8.3f}{star:1}{s['time_p95_ms_min']:>8.3f}{star:1}"
                f"{s['err_mean_m']:>10.3f}{s['err_max_m']:>9.3f}{half:>9}{s['heading_err_mean_deg']:>8.2f}{conv:>6}"
                f"  {settled}")
        if peer is not None:
            p = index.get((s["mode"], s["particles"], s["max_beams"]))
            if p is None:
                line += "  | (no peer row)"
            else:
                pc = "n/a" if p.get("converged") is None else f"{p['converged']}/{p.get('repeats', '?')}"
                line += (f"  | {p['time_med_ms_min']:>9.1f}{s['time_med_ms_min'] / p['time_med_ms_min']:>7.3f}"
                         f"{p['err_mean_m']:>9.3f}{s['err_mean_m'] / p['err_mean_m']:>7.2f}{pc:>10}")
        lines.append(line)
    return "\n".join(lines)


TABLE_NOTES = """\
beams = max_beams (beams used of the scan); upd = updates run; med/p95 ms = per-update time
(update + estimate) over the updates run, * = min over repeats; err = translational error of
the heaviest-cluster mean vs ground truth [m] (mean over repeats; max = worst); 2nd-half = mean
error over the last 50 % of the route; hdg = mean |heading error|; conv = runs whose error
stayed < 0.3 m over the last 50 % of the route; settled@m = route distance after which the
error stayed < 0.3 m, per repeat. Ratios = ours / peer's."""


def load_peer_summary(path: str | Path) -> list[dict]:
    """The ``summary`` records of a peer harness JSON (``peer_nav2_amcl.py --out``)."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except OSError as exc:
        raise InputError(f"{path}: cannot read peer JSON: {exc.strerror}") from None
    except json.JSONDecodeError as exc:
        raise FormatError(f"{path}: not valid JSON: {exc.msg} (line {exc.lineno})") from None
    summary = data.get("summary") if isinstance(data, dict) else None
    keys = ("mode", "particles", "max_beams", "time_med_ms_min", "err_mean_m")
    if not isinstance(summary, list) or not all(isinstance(s, dict) and all(k in s for k in keys) for s in summary):
        raise FormatError(f"{path}: no 'summary' list of records with keys {', '.join(keys)}")
    return summary
