"""The ``thermal`` section of a calibration report: what was compensated to 20 °C,
the temperatures' and time's span, and the fitted α with its identifiability."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from numpy.typing import ArrayLike

from calibration.ballbar_fits.thermal_fit import ALPHA_SIGMA_LIMIT_PPM_PER_K, AlphaFit
from calibration.campaigns.measurements import BallbarMeasurements, PositionMeasurements
from calibration.campaigns.thermal import (
    REFERENCE_TEMP_C,
    ThermalCompensation,
    axis_temperatures_C,
    span_summary,
)
from calibration.plans.pose_order import repeat_drift
from cpm_model.core.jsonable import to_json_builtin

__all__ = [
    "ALPHA_SIGMA_RATIO_LIMIT",
    "THERMAL_MODEL",
    "compensated_drift",
    "thermal_flags",
    "thermal_lines",
    "thermal_section",
]

THERMAL_MODEL = (
    "reading d_i taken with scale i at T_i = displacement d_i (1 + alpha_i (T_i - 20)) "
    "from the scale's datum (d_i = 0) at 20 C; bar reading l with the bar at T_b = "
    "distance l (1 + alpha_b (T_b - 20)) between the balls"
)
"""The model of :mod:`calibration.campaigns.thermal`, in one line for reports."""


def _alpha_section(af: AlphaFit) -> dict:
    return {
        "model": "one common alpha" if af.common else "one alpha per axis",
        "names": list(af.names),
        "alpha_ppm_per_K": to_json_builtin(af.alpha_ppm_per_K),
        "sigma_ppm_per_K": to_json_builtin(af.sigma_ppm_per_K),
        "corr_alpha_k": to_json_builtin(af.corr_alpha_k),
        "sigma_k_ppm_alpha_fitted": to_json_builtin(af.sigma_k_ppm),
        "identified": [bool(v) for v in af.identified],
        "sigma_limit_ppm_per_K": ALPHA_SIGMA_LIMIT_PPM_PER_K,
        "condition_number": af.condition_number,
        "steps": af.steps,
        "note": (
            "alpha fitted jointly with the kinematic parameters (variable projection); sigma "
            "from the residual variance and the joint Jacobian [J_x, J_alpha]; alpha_i is "
            f"identified when sigma <= {ALPHA_SIGMA_LIMIT_PPM_PER_K:g} ppm/K. The report's "
            "other sigma hold alpha fixed at its fitted value; sigma_k_ppm_alpha_fitted is "
            "sigma(k) with alpha free"
        ),
    }


def thermal_section(
    meas: BallbarMeasurements | PositionMeasurements,
    comp: ThermalCompensation,
    alpha_fit: AlphaFit | None = None,
) -> dict[str, Any]:
    """The JSON-able ``thermal`` section for the campaign `meas` (as read), what
    `compensate_campaign` did (`comp`) and the α fit, if any."""
    temps = axis_temperatures_C(meas)
    columns = {}
    if temps is not None:
        columns["axes"] = span_summary(temps)
        columns["axes"]["columns"] = "temp_C" if meas.axis_temp_C is None else "temp1_C..temp3_C"
    bar_temp = getattr(meas, "bar_temp_C", None)
    if bar_temp is not None:
        columns["bar"] = span_summary(bar_temp)
    time = None if meas.t_s is None else span_summary(meas.t_s)
    alpha = comp.scale_alpha_ppm_per_K
    source = comp.scale_source
    if alpha_fit is not None:
        alpha = to_json_builtin(alpha_fit.alpha_ppm_per_K)
        source = "fitted, see alpha_fit"
    compensated = comp.applied or alpha_fit is not None
    return {
        "reference_C": REFERENCE_TEMP_C,
        "compensated": compensated,
        "state": (
            "the machine at 20 C (compensated with the alpha below)"
            if compensated
            else "the machine at the campaign's temperature (not compensated)"
        ),
        "model": THERMAL_MODEL,
        "scale_alpha_ppm_per_K": None if alpha is None else list(alpha),
        "scale_alpha_source": source,
        "bar_alpha_ppm_per_K": comp.bar_alpha_ppm_per_K,
        "bar_alpha_source": comp.bar_source,
        "temperatures_C": columns or None,
        "time_s": time,
        "alpha_fit": None if alpha_fit is None else _alpha_section(alpha_fit),
        "notes": list(comp.notes),
    }


ALPHA_SIGMA_RATIO_LIMIT = 1.5
"""With α fitted, σ(k) with α free above this multiple of the report's σ(k) (α held) is
flagged: the report's σ(k) then understates the scale's uncertainty."""


def thermal_flags(section: dict[str, Any], sigma_k_ppm: Iterable[float] | None = None) -> list[str]:
    """Flags of a thermal section: temperatures without a model, α not identified, and
    (given the report's σ(k) [ppm], α held fixed) a σ(k) that α's freedom inflates."""
    flags = [f"thermal: {n}" for n in section["notes"] if "not compensated" in n]
    fit = section["alpha_fit"]
    if fit is not None and sigma_k_ppm is not None:
        free = fit["sigma_k_ppm_alpha_fitted"]
        ratio = [f / h if h else float("inf") for f, h in zip(free, sigma_k_ppm, strict=True)]
        if max(ratio) > ALPHA_SIGMA_RATIO_LIMIT:
            flags.append(
                "thermal: with alpha fitted sigma(k) is "
                f"{_list(free, '.3g')} ppm, {_list(ratio, '.2f')} x the scale sigma of this "
                "report (which holds alpha fixed; corr(alpha, k) "
                f"{_list(fit['corr_alpha_k'], '+.2f')}):"
                " read sigma_k_ppm_alpha_fitted; temperatures spread over the poses separate "
                "alpha from k (for a ball bar: cpm plan --order balanced)"
            )
    if fit is not None:
        for name, a, sd, ok in zip(
            fit["names"],
            fit["alpha_ppm_per_K"],
            fit["sigma_ppm_per_K"],
            fit["identified"],
            strict=False,
        ):
            if not ok:
                span = section["temperatures_C"]["axes"]["span"]
                flags.append(
                    f"thermal: {name} = {a:.3g} +/- {sd:.3g} ppm/K is not identified by this "
                    f"campaign (sigma > {fit['sigma_limit_ppm_per_K']:g} ppm/K; temperature "
                    f"span {max(span):.3g} K): give alpha in the machine file's [thermal] "
                    "instead of --fit-alpha, or widen the temperature span"
                )
    return flags


def _list(values: Iterable[float], spec: str) -> str:
    return ", ".join(format(v, spec) for v in values)


def thermal_lines(section: dict) -> list[str]:
    """The summary lines of a thermal section (none for a campaign without temperatures
    and a machine without a thermal model)."""
    temps, time = section["temperatures_C"], section["time_s"]
    if temps is None and time is None and section["scale_alpha_ppm_per_K"] is None:
        return []
    lines = [f"  thermal: {section['state']}"]
    if temps is not None and "axes" in temps:
        ax = temps["axes"]
        lines.append(
            f"    axis temperatures ({ax['columns']}): {_list(ax['min'], '.2f')} to "
            f"{_list(ax['max'], '.2f')} C, span {_list(ax['span'], '.2f')} K"
        )
    if temps is not None and "bar" in temps:
        bar = temps["bar"]
        lines.append(
            f"    bar temperature: {bar['min']:.2f} to {bar['max']:.2f} C, span {bar['span']:.2f} K"
        )
    if time is not None:
        lines.append(f"    time: {time['min']:g} to {time['max']:g} s")
    alpha = section["scale_alpha_ppm_per_K"]
    if alpha is not None:
        lines.append(
            f"    scale alpha {_list(alpha, '.3g')} ppm/K ({section['scale_alpha_source']})"
        )
    if section["bar_alpha_ppm_per_K"] is not None:
        lines.append(
            f"    bar alpha {section['bar_alpha_ppm_per_K']:.3g} ppm/K "
            f"({section['bar_alpha_source']})"
        )
    fit = section["alpha_fit"]
    if fit is not None:
        lines.append(
            f"    alpha fitted ({fit['model']}): sigma {_list(fit['sigma_ppm_per_K'], '.2g')} "
            f"ppm/K, corr(alpha, k) {_list(fit['corr_alpha_k'], '+.2f')}, sigma(k) with "
            f"alpha free {_list(fit['sigma_k_ppm_alpha_fitted'], '.3g')} ppm"
        )
    for note in section["notes"]:
        if "not compensated" not in note:  # those are flags already
            lines.append(f"    note: {note}")
    return lines


def compensated_drift(
    raw_d_mm: ArrayLike, residuals_mm: ArrayLike, sigma_um: float
) -> tuple[dict[str, Any] | None, list[str]]:
    """(the ``report.drift`` object, its flags) of a compensated ball-bar fit: repeated
    poses are found by their raw readings (compensation makes them differ), and the
    change from first to last visit is that of the fit residual [µm], the drift the
    thermal model left. (None, []) without repeated readings."""
    drift = repeat_drift(raw_d_mm, residuals_mm, sigma_um)
    if drift is None:
        return None, []
    section = {
        "repeated_readings": int(drift.change_um.size),
        "rows": [list(r) for r in drift.rows],
        "change_um": to_json_builtin(drift.change_um),
        "mean_change_um": drift.mean_change_um,
        "rms_change_um": drift.rms_change_um,
        "noise_sigma_um": sigma_um,
        "chi2": drift.chi2,
        "limit": drift.limit,
        "flagged": drift.flagged,
        "explanation": (
            "after the thermal compensation to 20 C: readings repeated at different rows "
            "(identical raw readings); change = fit residual at the last visit minus the "
            "first, the drift the thermal model did not explain; chi2 = "
            "sum((change / (sigma sqrt 2))^2) / N with sigma the instrument noise "
            "(accuracy / sqrt 3); flagged when chi2 > 1 + 3 sqrt(2 / N)"
        ),
    }
    flags = []
    if drift.flagged:
        flags.append(
            f"drift: {drift.change_um.size} repeated readings changed by "
            f"{drift.rms_change_um:.3g} um RMS (mean {drift.mean_change_um:+.3g} um) after the "
            f"thermal compensation, above the instrument noise (chi2 {drift.chi2:.2f} > "
            f"{drift.limit:.2f}): drift the thermal model does not explain"
        )
    return section, flags
