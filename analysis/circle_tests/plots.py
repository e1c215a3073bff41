"""Circular-test figures and files: the ball-bar polar plot (PNG) and the trace CSV.

Figures are drawn with matplotlib's object API on an Agg canvas (no display, no
pyplot state). Files are written atomically and never overwrite without `force`.
"""

from __future__ import annotations

import io
import math
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from analysis.circle_tests.metrics import CircleMetrics
from analysis.circle_tests.simulation import CircleTest
from cpm_model.core.guarded_files import atomic_write_text, check_output_path

__all__ = [
    "TRACE_CSV_HEADER",
    "atomic_write_bytes",
    "figure_png_bytes",
    "new_figure",
    "polar_figure",
    "save_figure_png",
    "save_polar_png",
    "save_script_figures",
    "save_trace_csv",
    "trace_csv_text",
]

TRACE_CSV_HEADER = "angle_deg,direction,radial_error_um,x_mm,y_mm,z_mm"
"""Trace CSV columns: commanded angle, ccw/cw, Δr [µm], commanded point (controller frame)."""

_AXIS = "XYZ"
_COLOURS = {"ccw": "tab:blue", "cw": "tab:red"}
_STYLES = {"ccw": "-", "cw": "--"}


def _signed(value: float, fmt: str = ".1f") -> str:
    """'+1.5', '−2.0', '0.0' (typographic minus, no negative zero)."""
    text = format(abs(value), fmt)
    if float(text) == 0.0:
        return text
    return ("+" if value > 0 else "−") + text


def _plain(value: float, fmt: str = ".1f") -> str:
    """Like format() but with a typographic minus and no negative zero."""
    text = _signed(value, fmt)
    return text[1:] if text.startswith("+") else text


def atomic_write_bytes(path: str | Path, data: bytes, force: bool = False) -> Path:
    """Write bytes atomically (`cpm_model.core.guarded_files.atomic_write_text`)."""
    return atomic_write_text(path, data, force=force)


def new_figure(width_in: float, height_in: float) -> Figure:
    """A matplotlib Figure attached to an Agg canvas."""
    fig = Figure(figsize=(width_in, height_in))
    FigureCanvasAgg(fig)
    return fig


def figure_png_bytes(fig: Figure, dpi: int = 110) -> bytes:
    """The PNG encoding of a figure."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


def save_figure_png(fig: Figure, path: str | Path, force: bool = False, dpi: int = 110) -> Path:
    """Write a figure as PNG atomically (refuses to overwrite unless `force`)."""
    check_output_path(path, force)
    return atomic_write_bytes(path, figure_png_bytes(fig, dpi=dpi), force=force)


def save_script_figures(namespace: dict[str, object], folder: str | Path) -> Path:
    """Save every open pyplot figure and every `Figure` bound in `namespace` (a
    script's ``globals()``) as PNG files in `folder` (created); print and return it.

    What a tutorial does when it runs on its own rather than in the documentation.
    """
    import matplotlib.pyplot as plt

    figures = {f"pyplot_{n}": plt.figure(n) for n in plt.get_fignums()}
    for name, value in list(namespace.items()):
        if isinstance(value, Figure) and value.canvas.manager is None:  # outside pyplot
            figures.setdefault(name, value)
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    for name, figure in figures.items():
        figure.savefig(out / f"{name}.png", dpi=110)
    print(f"saved {len(figures)} figure(s) as PNG files in {out.resolve()}")
    return out


def _nice_span(value: float) -> float:
    """Smallest 1-2-5 × 10^k not below value (at least 0.01)."""
    value = max(float(value), 0.01)
    exp = math.floor(math.log10(value))
    for mant in (1.0, 2.0, 2.5, 5.0, 10.0):
        span = mant * 10.0**exp
        if span >= value * (1 - 1e-12):
            return span
    return 10.0 ** (exp + 1)


def _closed(angle: np.ndarray, radial: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return np.append(angle, angle[0]), np.append(radial, radial[0])


def polar_figure(test: CircleTest, metrics: CircleMetrics, title: str | None = None) -> Figure:
    """Ball-bar polar plot: Δr magnified about the nominal circle, CCW and CW overlaid.

    The nominal circle (Δr = 0) is the dashed ring; the rings are labelled in µm of
    radial deviation (the scale is chosen from max |Δr|); angles are the commanded
    φ from +e_a towards +e_b, drawn counter-clockwise. The legend carries the metrics.
    """
    spec = test.spec
    a, b = spec.axes
    peak = max(float(np.max(np.abs(tr.radial_um))) for tr in test.traces)
    span = _nice_span(1.05 * peak)
    fig = new_figure(7.2, 8.0)
    ax = fig.add_axes((0.08, 0.215, 0.84, 0.66), projection="polar")
    ax.set_rorigin(-2.0 * span)  # type: ignore[attr-defined]  # a PolarAxes
    ax.set_ylim(-span, span)
    ticks = np.linspace(-span, span, 5)
    ax.set_yticks(ticks)
    ax.set_yticklabels([f"{_signed(t, 'g')} µm" for t in ticks], fontsize=8)
    ax.set_rlabel_position(112.5)  # type: ignore[attr-defined]
    ax.set_xticks(np.radians(np.arange(0, 360, 45)))
    names = {0: f"+{_AXIS[a]}", 90: f"+{_AXIS[b]}", 180: f"−{_AXIS[a]}", 270: f"−{_AXIS[b]}"}
    ax.set_xticklabels([names.get(int(d), f"{int(d)}°") for d in range(0, 360, 45)])
    ring = np.linspace(0.0, 2.0 * np.pi, 721)
    handles = [
        ax.plot(
            ring, np.zeros_like(ring), "k--", lw=1.0, label=f"nominal R = {spec.radius_mm:g} mm"
        )[0]
    ]
    per_dir = {"ccw": metrics.ccw, "cw": metrics.cw}
    for tr in test.traces:
        phi, dr = _closed(tr.angle_rad, tr.radial_um)
        g = per_dir[tr.direction].circular_deviation_G_um
        (line,) = ax.plot(
            phi,
            dr,
            _STYLES[tr.direction],
            color=_COLOURS[tr.direction],
            lw=1.4,
            label=f"{tr.direction.upper()}: G = {g:.1f} µm",
        )
        handles.append(line)
    diag = metrics.diagnostics
    text = [
        f"max |radial error| = {metrics.max_abs_radial_error_um:.1f} µm",
        f"G(b) = {metrics.bidirectional_G_um:.1f} µm,  H = {metrics.hysteresis_H_um:.1f} µm",
        f"F_max = {_signed(metrics.F_max_um)} µm,  F_min = {_signed(metrics.F_min_um)} µm",
        f"squareness = {_signed(diag.squareness_um_per_m)} µm/m",
        f"scale mismatch = {_signed(diag.scale_mismatch_um_per_m)} µm/m",
        f"reversal {diag.axes[0]}/{diag.axes[1]} = "
        f"{_plain(diag.reversal_um[0])}/{_plain(diag.reversal_um[1])} µm,  "
        f"servo mismatch = {_plain(diag.servo_mismatch_um)} µm",
    ]
    handles += [Line2D([], [], linestyle="none", label=t) for t in text]
    fig.legend(handles=handles, loc="lower center", ncol=2, fontsize=8.5, frameon=True)
    c = spec.center_mm
    fig.suptitle(
        title
        or (
            f"Circular test {spec.plane}, R = {spec.radius_mm:g} mm, centre "
            f"({_plain(c[0], 'g')}, {_plain(c[1], 'g')}, {_plain(c[2], 'g')}) mm\n"
            f"radial deviation, {span / 2:g} µm/div"
        ),
        fontsize=11,
    )
    return fig


def save_polar_png(
    test: CircleTest, metrics: CircleMetrics, path: str | Path, force: bool = False
) -> Path:
    """Write the polar plot PNG atomically."""
    check_output_path(path, force)
    return save_figure_png(polar_figure(test, metrics), path, force=force)


def trace_csv_text(test: CircleTest, frame: str | None = None) -> str:
    """The trace CSV: CCW rows then CW rows, each in travel order.

    Columns (TRACE_CSV_HEADER): commanded angle φ [deg, 0–360), direction (ccw/cw),
    radial deviation Δr [µm], commanded point x, y, z [mm, controller frame]. With
    ``frame`` (the controller's frame, e.g. "base" or "reduced") a first comment line
    ``# frame: …`` names it.
    """
    lines = [TRACE_CSV_HEADER]
    if frame is not None:
        lines.insert(0, f"# frame: {frame} (x_mm,y_mm,z_mm: commanded points, controller frame)")
    for tr in test.traces:
        deg = np.degrees(tr.angle_rad)
        for j in range(deg.size):
            x, y, z = tr.p_cmd_mm[j]
            lines.append(
                f"{deg[j]:.6f},{tr.direction},{tr.radial_um[j]:.6f},{x:.6f},{y:.6f},{z:.6f}"
            )
    return "\n".join(lines) + "\n"


def save_trace_csv(test: CircleTest, path: str | Path, force: bool = False) -> Path:
    """Write the trace CSV atomically."""
    return atomic_write_text(path, trace_csv_text(test), force=force)
