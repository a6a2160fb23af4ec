"""Figures: floor plans, trajectories and error curves (matplotlib lives only here and in the CLI)."""

from __future__ import annotations

from pathlib import Path

from tagloc.atomic import save_figure_atomic


def draw_floor_plan(ax, world) -> None:
    """Draw ``world``'s rooms, walls, doors, obstacles and ceiling markers (with ids) on ``ax``."""
    from matplotlib.patches import Polygon

    from tagloc.sim.world import DOOR, ROOM, WALL

    ax.add_patch(Polygon(world.outline, closed=True, facecolor="#f4f1ea", edgecolor="none", zorder=0))
    for kind, style in (
        (ROOM, dict(color="#b9b9b9", lw=1.0, ls=(0, (4, 3)))),
        (WALL, dict(color="#3b3b3b", lw=2.4, solid_capstyle="butt")),
    ):
        for x0, y0, x1, y1 in world.segments[world.segment_kind == kind]:
            ax.plot([x0, x1], [y0, y1], zorder=2, **style)
    doors = world.segment_kind == DOOR
    for (x0, y0, x1, y1), glass in zip(world.segments[doors], world.segment_glass[doors], strict=True):
        colour = "#4fa3d9" if glass else "#8b5a2b"
        ax.plot([x0, x1], [y0, y1], color=colour, lw=3.2, solid_capstyle="butt", zorder=3)
    for ob in world.obstacles:
        colour = "#d62728" if ob.kind == "cabinet" else "#2ca02c" if ob.kind == "vehicle" else "#7f7f7f"
        ax.add_patch(
            Polygon(ob.polygon, closed=True, facecolor=colour, edgecolor="black", lw=0.8, alpha=0.85, zorder=3)
        )
        cx, cy = ob.polygon.mean(axis=0)
        label = "cabinets" if ob.kind == "cabinet" else "Eco Buggy" if ob.kind == "vehicle" else ob.name
        span = ob.polygon.max(axis=0) - ob.polygon.min(axis=0)
        ax.text(
            cx,
            cy,
            label,
            ha="center",
            va="center",
            fontsize=6.5,
            color="white",
            weight="bold",
            zorder=4,
            rotation=90 if span[1] > span[0] else 0,
        )

    half = world.marker_sizes / 2
    for mid, (x, y, _, _), h in zip(world.marker_ids, world.marker_poses, half, strict=True):
        ax.add_patch(
            Polygon(
                [[x - h, y - h], [x + h, y - h], [x + h, y + h], [x - h, y + h]],
                closed=True,
                facecolor="black",
                edgecolor="black",
                zorder=8,
            )
        )
        ax.text(
            x + 0.18,
            y + 0.18,
            str(mid),
            fontsize=8,
            color="black",
            weight="bold",
            zorder=9,
            bbox=dict(boxstyle="round,pad=0.12", facecolor="#fff3b0", edgecolor="none", alpha=0.9),
        )


ROUTE_COLOURS = ("tab:blue", "tab:orange", "tab:purple", "tab:cyan", "tab:olive")


def draw_world(world, out: Path, routes: list[str] = (), dpi: int = 150) -> None:
    """Draw ``world``'s floor plan (as the dissertation's Figure 4.8) with ``routes`` to ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    xmin, ymin = world.segments.reshape(-1, 2).min(axis=0)
    xmax, ymax = world.segments.reshape(-1, 2).max(axis=0)
    width = 13.0
    fig, ax = plt.subplots(figsize=(width, width * (ymax - ymin + 2) / (xmax - xmin + 2) + 0.6))
    draw_floor_plan(ax, world)
    graph = world.waypoints
    if graph is not None:
        for a, b in graph.edges:
            pa, pb = graph.poses[a], graph.poses[b]
            ax.plot([pa[0], pb[0]], [pa[1], pb[1]], color="#9a9a9a", lw=0.8, ls=":", zorder=4)
        ax.scatter(
            graph.poses[:, 0],
            graph.poses[:, 1],
            s=14,
            marker="o",
            facecolor="white",
            edgecolor="#555555",
            lw=0.8,
            zorder=6,
            label="waypoints",
        )
        if "narrow_door" in graph.names:
            x, y = graph.poses[graph.names.index("narrow_door"), :2]
            ax.annotate(
                "narrow door",
                xy=(x + 0.15, y + 0.25),
                xytext=(x + 2.2, y - 1.4),
                fontsize=8,
                zorder=9,
                arrowprops=dict(arrowstyle="->", color="black", lw=0.8),
            )
        for k, route in enumerate(routes):
            nodes = graph.route(route)
            xy = graph.poses[[graph.index(i) for i in nodes], :2]
            off = 0.12 * (k - (len(routes) - 1) / 2)
            colour = ROUTE_COLOURS[k % len(ROUTE_COLOURS)]
            ax.plot(
                xy[:, 0] + off,
                xy[:, 1] + off,
                color=colour,
                lw=2.0,
                alpha=0.9,
                zorder=5,
                label=f"route {route}: {graph.names[graph.index(nodes[0])]} → {graph.names[graph.index(nodes[-1])]}",
            )
            ax.annotate(
                "",
                xy=xy[-1] + off,
                xytext=xy[-2] + off,
                zorder=5,
                arrowprops=dict(arrowstyle="-|>", color=colour, lw=2.0, mutation_scale=14),
            )
            ax.scatter([xy[0, 0] + off], [xy[0, 1] + off], s=40, color=colour, marker="s", zorder=7)

    ax.plot([], [], color="#3b3b3b", lw=2.4, label="walls")
    ax.plot([], [], color="#4fa3d9", lw=3.2, label="glass doors")
    ax.plot([], [], color="#8b5a2b", lw=3.2, label="doors")
    ax.plot([], [], color="#b9b9b9", lw=1.0, ls=(0, (4, 3)), label="rooms (behind glass, not mapped)")
    ax.scatter([], [], marker="s", color="black", s=16, label="ceiling markers (id)")
    ax.set_xlim(xmin - 1.0, xmax + 1.0)
    ax.set_ylim(ymin - 1.0, ymax + 1.0)
    ax.set_aspect("equal")
    ax.set_xticks(range(int(np.floor(xmin)), int(xmax) + 2, 2))
    ax.set_yticks(range(int(np.floor(ymin)), int(ymax) + 2, 2))
    ax.grid(True, lw=0.3, alpha=0.5)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(
        f"World '{world.name}': floor plan, {len(world.marker_ids)} ceiling markers at "
        f"{world.ceiling_height:g} m (map frame: marker 0 at the origin)"
    )
    ax.legend(loc="lower left", fontsize=7.5, framealpha=0.95)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    save_figure_atomic(fig, out, dpi=dpi)
    plt.close(fig)


def _figure_for_world(world, width: float = 11.0):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pts = world.segments.reshape(-1, 2)
    (xmin, ymin), (xmax, ymax) = pts.min(axis=0), pts.max(axis=0)
    fig, ax = plt.subplots(figsize=(width, width * (ymax - ymin + 2) / (xmax - xmin + 2) + 0.5))
    ax.set_xlim(xmin - 1.0, xmax + 1.0)
    ax.set_ylim(ymin - 1.0, ymax + 1.0)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    return fig, ax


def draw_run(world, traces: dict, title: str, out: Path, arrow_every_s: float = 1.0, dpi: int = 110) -> None:
    """A run as the dissertation's Figures 6.3–6.14: ground truth as green arrows, the estimate as
    red arrows, marker fixes as black dots, on the floor plan."""
    import matplotlib.pyplot as plt
    import numpy as np

    fig, ax = _figure_for_world(world)
    draw_floor_plan(ax, world)
    t, gt, est = traces["t"], traces["gt"], traces["est"]
    if len(t):
        step = max(1, int(round(arrow_every_s / max(np.median(np.diff(t)), 1e-3)))) if len(t) > 1 else 1
        k = np.arange(0, len(t), step)
        for poses, colour, label, width in ((gt, "#2ca02c", "ground truth", 0.0036),
                                            (est, "#d62728", "estimate", 0.0018)):
            ax.quiver(poses[k, 0], poses[k, 1], np.cos(poses[k, 2]), np.sin(poses[k, 2]), color=colour,
                      scale=45, width=width, zorder=10, label=label)
    fixes = traces.get("fixes")
    if fixes is not None and len(fixes):
        ax.scatter(fixes[:, 0], fixes[:, 1], s=3, color="black", zorder=11, label="marker fixes")
    teleport = traces.get("teleport")
    if teleport is not None and len(teleport) == 2:
        ax.annotate("", xy=teleport[1], xytext=teleport[0], zorder=12,
                    arrowprops=dict(arrowstyle="-|>", color="#1f77b4", lw=2.0, ls="--",
                                    connectionstyle="arc3,rad=0.6", mutation_scale=16))
        ax.text(*(teleport.mean(axis=0) + [0.0, 1.2]), "teleport", color="#1f77b4", ha="center", fontsize=9,
                weight="bold", zorder=12)
        ax.plot([], [], color="#1f77b4", lw=2.0, ls="--", label="teleport (kidnapping)")
    ax.set_title(title)
    ax.legend(loc="lower left", fontsize=8)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    save_figure_atomic(fig, out, dpi=dpi)
    plt.close(fig)


def draw_error_curves(curves: list[tuple[str, object, object]], title: str, out: Path, dpi: int = 110) -> None:
    """Position error [m] over distance travelled [m], one line per (label, distance, error)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 4.2))
    for label, dist, err in curves:
        ax.plot(dist, err, lw=1.2, label=label)
    ax.set_yscale("log")
    ax.set_xlabel("distance travelled [m]")
    ax.set_ylabel("position error [m]")
    ax.grid(True, which="both", lw=0.3, alpha=0.6)
    ax.set_title(title)
    ax.legend(fontsize=8, ncol=3)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    save_figure_atomic(fig, out, dpi=dpi)
    plt.close(fig)


def draw_drive_comparison(world, paths: dict[str, list], title: str, out: Path, dpi: int = 110) -> None:
    """Ground-truth paths (K, 2) of runs per mode (``{"graph": [...], "nav:reactive": [...]}``: the
    drive, and optionally how the people treat the robot) on the floor plan, one colour per mode."""
    import matplotlib.pyplot as plt

    colours = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd"]
    fig, ax = _figure_for_world(world)
    draw_floor_plan(ax, world)
    for m, (mode, runs) in enumerate(paths.items()):
        drive, _, pedestrians = mode.partition(":")
        label = f"--drive {drive}" + (f", {pedestrians} people" if pedestrians else "")
        for k, xy in enumerate(runs):
            ax.plot(xy[:, 0], xy[:, 1], color=colours[m % len(colours)], lw=1.0, alpha=0.7, zorder=10,
                    label=label if k == 0 else None)
    ax.set_title(title)
    ax.legend(loc="lower left", fontsize=8)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    save_figure_atomic(fig, out, dpi=dpi)
    plt.close(fig)


def draw_survey(world, surveys: dict, out: Path, scale: float = 100.0, dpi: int = 110) -> None:
    """Surveyed markers on the floor plan: each survey's error (surveyed − true position) as an
    arrow and its 3-sigma position ellipse, both magnified ``scale`` times, from the true marker.

    ``surveys`` maps a label to a :class:`~tagloc.markers.survey.SurveyResult`.
    """
    import matplotlib.pyplot as plt
    import numpy as np
    from matplotlib.patches import Ellipse

    fig, ax = _figure_for_world(world)
    draw_floor_plan(ax, world)
    truth = world.marker_database()
    for (label, result), color in zip(surveys.items(), ("tab:blue", "tab:red", "tab:purple"), strict=False):
        for k, s in enumerate(result.markers):
            t = truth[s.marker.id]
            d = scale * np.array([s.marker.x - t.x, s.marker.y - t.y])
            ax.annotate("", xy=(t.x + d[0], t.y + d[1]), xytext=(t.x, t.y),
                        arrowprops=dict(arrowstyle="->", color=color, lw=1.2))
            vals, vecs = np.linalg.eigh(s.cov[:2, :2])
            angle = np.degrees(np.arctan2(vecs[1, 1], vecs[0, 1]))
            w, h = 2.0 * 3.0 * scale * np.sqrt(np.maximum(vals[::-1], 0.0))
            ax.add_patch(Ellipse((t.x + d[0], t.y + d[1]), w, h, angle=angle, fill=False, color=color, lw=0.8,
                                 label=label if k == 0 else None))
    ax.legend(loc="lower left", fontsize=8)
    ax.set_title(f"Marker survey: error and 3-sigma ellipse, magnified {scale:g}x")
    fig.tight_layout()
    save_figure_atomic(fig, out, dpi=dpi)
    plt.close(fig)


#: Colour of each loop-closure fate in :func:`draw_slam_debug`.
CLOSURE_COLOURS = {"accepted": "#2ca02c", "free_space": "#d62728", "odometry": "#ff7f0e", "group": "#9467bd",
                   "switched_off": "#e377c2"}


def draw_slam_debug(grid, poses, closures: dict, title: str, out: Path, dpi: int = 110) -> None:
    """The SLAM map with its trajectory and every verified loop-closure candidate.

    An accepted closure is a green line from the node to the centre of its submap. A rejected one
    is a line from the node to where the closure would have put it, coloured by the reason
    (free space, odometry, group, switched off by the back-end).

    Parameters
    ----------
    grid : OccupancyGrid
    poses : ndarray, shape (N, 3)
        base_link in map [m, rad].
    closures : dict
        :func:`tagloc.slam.mapper.closure_table`.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from matplotlib.collections import LineCollection

    img = np.where(grid.data < 0, 0.8, 1.0 - grid.data / 100.0)
    h, w = grid.data.shape
    fig, ax = plt.subplots(figsize=(8, 8 * h / max(w, 1) + 0.6), dpi=dpi)
    ax.imshow(img, cmap="gray", origin="lower", extent=grid.extent, vmin=0, vmax=1, interpolation="nearest")
    ax.plot(poses[:, 0], poses[:, 1], "-", color="tab:blue", lw=0.4, alpha=0.5)
    status = closures["status"]
    for fate, colour in CLOSURE_COLOURS.items():
        pick = status == fate
        end = closures["submap_xy"] if fate == "accepted" else closures["implied_xy"]
        segs = np.stack([closures["node_xy"][pick], end[pick]], axis=1)
        ax.add_collection(LineCollection(segs, colors=colour, linewidths=0.6 if fate == "accepted" else 1.2,
                                         alpha=0.5 if fate == "accepted" else 0.9))
        ax.plot([], [], color=colour, label=f"{fate.replace('_', ' ')}: {int(pick.sum())}")
    ax.legend(loc="upper right", fontsize=7, framealpha=0.85)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    save_figure_atomic(fig, out)
    plt.close(fig)
