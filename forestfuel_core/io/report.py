"""report.png: the CHM with crown outlines and treetops, a scale bar, a north arrow and the
stand totals, so a person can check a run at a glance (matplotlib, Agg, no display)."""

from __future__ import annotations

import math
import warnings
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import pyproj
from matplotlib import patheffects
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.offsetbox import AnchoredOffsetbox, AuxTransformBox, TextArea, VPacker
from matplotlib.patches import Rectangle

with warnings.catch_warnings():
    # Debian's system mpl_toolkits beside a pip matplotlib: 3-D axes (unused here) are missing
    warnings.filterwarnings("ignore", message="Unable to import Axes3D")
    from matplotlib.figure import Figure
from skimage.segmentation import find_boundaries

from forestfuel_core.atomic import atomic_file
from forestfuel_core.grid import GridSpec

DPI = 110
OUTLINE_PIXELS = 1600
"""The map is drawn from at most this many cells across (a larger grid is decimated), and
crown outlines are traced on a raster about this many pixels across."""


class MapRasters(NamedTuple):
    """The CHM and crown labels as the map draws them: every `step`-th cell of each."""

    chm_m: np.ndarray
    labels: np.ndarray
    step: int


def map_rasters(chm_m: np.ndarray, labels: np.ndarray, grid: GridSpec) -> MapRasters:
    """`chm_m` and `labels` (on `grid`) decimated for the map: it is under 800 pixels wide,
    and resampling, outlining and compositing a large grid whole took seconds and 0.3 GB.
    Contiguous copies, small enough to hand to another process."""
    step = max(1, -(-max(grid.width, grid.height) // OUTLINE_PIXELS))
    return MapRasters(
        np.ascontiguousarray(chm_m[::step, ::step]),
        np.ascontiguousarray(labels[::step, ::step]),
        step,
    )


def write_report(
    path: str | Path,
    chm_m: np.ndarray,
    grid: GridSpec,
    labels: np.ndarray,
    tops,
    summary: dict[str, Any],
) -> Path:
    """Draw the report, atomically: the CHM (metres, on `grid`) with the crown outlines of
    `labels` (crown ids on `grid`, 0 = none) and the `tops` (a GeoDataFrame of points), and
    the stand totals of `summary` (summary.json's content)."""
    return draw_report(path, map_rasters(chm_m, labels, grid), grid, points_xy(tops), summary)


def points_xy(points) -> np.ndarray:
    """(n, 2) x, y of a GeoDataFrame of points, as `draw_report` takes the treetops."""
    return np.c_[points.geometry.x.to_numpy(), points.geometry.y.to_numpy()]


def draw_report(
    path: str | Path,
    rasters: MapRasters,
    grid: GridSpec,
    tops_xy: np.ndarray,
    summary: dict[str, Any],
) -> Path:
    """`write_report` from its `map_rasters` and the treetops' (n, 2) coordinates."""
    figure = Figure(figsize=(12.0, 8.0), dpi=DPI)
    FigureCanvasAgg(figure)
    chm_ax = figure.add_axes((0.09, 0.08, 0.60, 0.82))
    table_ax = figure.add_axes((0.76, 0.08, 0.23, 0.82))
    _draw_map(chm_ax, rasters, grid, tops_xy)
    _draw_totals(table_ax, summary)
    figure.suptitle(
        f"ForestFuel: {summary['tree_count']:,} trees, {summary['fuel_load_t']:,.1f} t of fuel",
        x=0.06,
        ha="left",
        fontsize=15,
    )
    with atomic_file(path) as tmp:
        figure.savefig(tmp, format="png", dpi=DPI)
    return Path(path)


def _draw_map(ax, rasters: MapRasters, grid: GridSpec, tops_xy: np.ndarray) -> None:
    x0, y1 = grid.x_min, grid.y_max
    x1, y0 = x0 + grid.width * grid.cell_size_m, y1 - grid.height * grid.cell_size_m
    chm_m, labels, step = rasters
    extent = (
        x0,
        x0 + chm_m.shape[1] * step * grid.cell_size_m,
        y1 - chm_m.shape[0] * step * grid.cell_size_m,
        y1,
    )
    finite = chm_m[np.isfinite(chm_m)]
    top = float(np.percentile(finite, 99.5)) if finite.size else 1.0
    image = ax.imshow(
        chm_m,
        extent=extent,
        origin="upper",
        cmap="viridis",
        vmin=0.0,
        vmax=max(top, 1.0),
        interpolation="antialiased",
    )
    bar_ax = ax.inset_axes((1.02, 0.0, 0.03, 1.0))  # follows the map's drawn height
    ax.get_figure().colorbar(image, cax=bar_ax, label="canopy height (m)")
    # outlines drawn on a finer raster, so they stay thin on small grids
    factor = max(1, OUTLINE_PIXELS // max(labels.shape))
    fine = np.repeat(np.repeat(labels, factor, axis=0), factor, axis=1)
    outlines = find_boundaries(fine, mode="inner")
    overlay = np.zeros((*outlines.shape, 4), dtype=np.float32)
    overlay[outlines] = (1.0, 1.0, 1.0, 0.8)
    ax.imshow(overlay, extent=extent, origin="upper", interpolation="nearest")
    if len(tops_xy):
        size = float(np.clip(3000.0 / len(tops_xy), 1.0, 16.0))
        ax.scatter(
            tops_xy[:, 0],
            tops_xy[:, 1],
            s=size,
            c="#e8172c",
            marker="o",
            linewidths=0,
            label="treetop",
        )
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.ticklabel_format(useOffset=False, style="plain")
    ax.tick_params(labelsize=8)
    name = grid.crs.name if grid.crs is not None else "unknown CRS"
    ax.set_xlabel(f"easting (m), {name}", fontsize=9)
    ax.set_ylabel("northing (m)", fontsize=9)
    length = _scale_length(x1 - x0)
    bar = AuxTransformBox(ax.transData)
    bar.add_artist(Rectangle((0, 0), length, (y1 - y0) / 150, facecolor="black"))
    scale_bar = AnchoredOffsetbox(
        "lower left",
        child=VPacker(children=[bar, TextArea(_metres(length))], align="center", pad=0, sep=4),
        pad=0.5,
        borderpad=0.8,
        frameon=True,
    )
    ax.add_artist(scale_bar)
    _north_arrow(ax, grid)


def _scale_length(width_m: float) -> float:
    """A round length (1, 2 or 5 x 10^k m) near a fifth of the map's width."""
    target = width_m / 5.0
    power = 10.0 ** math.floor(math.log10(target))
    return max(step * power for step in (1.0, 2.0, 5.0) if step * power <= target)


def _metres(length_m: float) -> str:
    return f"{length_m / 1000:g} km" if length_m >= 1000 else f"{length_m:g} m"


def _north_arrow(ax, grid: GridSpec) -> None:
    """An arrow to true north: in a UTM grid it differs from grid north by the meridian
    convergence (up to a few degrees), so it is computed, not assumed."""
    dx, dy = 0.0, 1.0
    if grid.crs is not None and grid.crs.is_projected:
        cx = grid.x_min + grid.width * grid.cell_size_m / 2
        cy = grid.y_max - grid.height * grid.cell_size_m / 2
        to_geo = pyproj.Transformer.from_crs(grid.crs, grid.crs.geodetic_crs, always_xy=True)
        lon, lat = to_geo.transform(cx, cy)
        north_x, north_y = to_geo.transform(lon, lat + 1e-3, direction="INVERSE")
        if math.isfinite(north_x) and math.isfinite(north_y):
            norm = math.hypot(north_x - cx, north_y - cy)
            dx, dy = (north_x - cx) / norm, (north_y - cy) / norm
    halo = [patheffects.withStroke(linewidth=3, foreground="black")]
    tip = (0.94, 0.90)
    ax.annotate(
        "",
        xy=tip,
        xycoords="axes fraction",
        xytext=(-dx * 36, -dy * 36),
        textcoords="offset points",
        arrowprops={
            "arrowstyle": "-|>,head_width=0.4,head_length=0.8",
            "color": "white",
            "lw": 2.5,
            "path_effects": halo,
        },
    )
    ax.annotate(
        "N",
        xy=tip,
        xycoords="axes fraction",
        xytext=(dx * 10, dy * 10),
        textcoords="offset points",
        ha="center",
        va="center",
        fontsize=13,
        fontweight="bold",
        color="white",
        path_effects=halo,
    )


def _draw_totals(ax, summary: dict[str, Any]) -> None:
    ax.axis("off")
    rows = [
        ["trees", f"{summary['tree_count']:,}"],
        ["canopy area", f"{summary['forest_area_m2'] / 1e4:,.2f} ha"],
        ["fuel load", f"{summary['fuel_load_t']:,.1f} t"],
    ]
    for species, totals in summary.get("species", {}).items():
        rows += [
            [f"{species}: trees", f"{totals['tree_count']:,}"],
            [f"{species}: area", f"{totals['area_m2'] / 1e4:,.2f} ha"],
            [f"{species}: LAI", f"{totals['lai']:.2f}"],
            [f"{species}: fuel", f"{totals['fuel_t']:,.1f} t"],
        ]
    table = ax.table(
        cellText=rows,
        colLabels=["stand totals", ""],
        loc="upper left",
        cellLoc="left",
        colLoc="left",
        colWidths=[0.6, 0.4],
    )
    table.auto_set_font_size(False)
    table.set_fontsize(10)
    table.scale(1.0, 1.5)
    grid = summary.get("grid", {})
    lines = [
        f"preset: {summary.get('preset', '')}",
        f"CRS: {grid.get('crs', '')}, cells {grid.get('cell_size_m', '')} m",
        f"latitude: {summary.get('latitude_deg', float('nan')):.3f} deg",
        f"forestfuel {summary.get('versions', {}).get('forestfuel', '')}",
    ]
    alignment = summary.get("alignment")
    if alignment:
        lines.append(f"Sim3 RMSE: {alignment.get('rmse_m', float('nan')):.3f} m")
    ax.text(
        0.0,
        0.02,
        "\n".join(lines),
        transform=ax.transAxes,
        fontsize=9,
        va="bottom",
        family="monospace",
    )
