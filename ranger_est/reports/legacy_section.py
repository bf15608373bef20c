"""The report's legacy section: Figures C-12 and C-13 from the legacy estimator's own variables.

C-12: the legacy leg angles (its sign convention, + from vertical to back) through heel-strike
resets on the first walking trial, with the true stance and swing angles. C-13: the same walk
with automatic gyro calibration on and the inner gyro gain started at half its nominal value.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..datasets.dataset import Dataset
from ..datasets.replay import estimator_context
from ..fusion import registry
from . import figures, metrics
from .report import LEGACY
from .standard_datasets import frame_times_s

#: Length of the Figure C-13 plot, s: the first minute (convergence takes steps).
C13_SECONDS_SHOWN = 60.0


def legacy_section(data: Dataset | None, names: list[str]) -> tuple[dict, dict]:
    """Figures C-12 and C-13 from the legacy estimator's own variables on the first walking trial."""
    if LEGACY not in names:
        return {"status": "absent", "reason": "the legacy estimator is not in this report"}, {}
    if data is None:
        return {"status": "absent", "reason": "the walking dataset is not in this report"}, {}
    t_s = frame_times_s(data.frames)
    context = estimator_context(data.metadata)
    model = registry.create(LEGACY, context)
    if not hasattr(model, "run_variables"):
        return {"status": "absent", "reason": "the legacy estimator does not expose its variables"}, {}
    run = model.run_variables(data.frames)
    v, est = run.variables, run.estimates
    resets = np.flatnonzero(est["reset_applied"])
    pngs = {}
    info = {"status": "ok", "seed": data.metadata.seed, "resets": int(resets.size)}
    late = resets[t_s[resets] >= 2.0]
    if late.size >= 3:
        lo, hi = late[0] - 50, late[2] + 50
        window = slice(max(lo, 0), min(hi, len(t_s)))
        inner = data.truth["stance"][window] == 1
        tr = data.truth[window]
        fig = figures.leg_angle_overlay(
            t_s[window],
            {name: v[name][window] for name in ("AngleStanceLeg", "AngleSwingLeg", "AngleGyroInner", "AngleGyroOuter")},
            t_s[late[:3]],
            "Figure C-12 style: legacy leg angles through heel-strike resets (walking, + from vertical to back)",
            truth={
                "true stance leg": -np.where(inner, tr["theta_inner"], tr["theta_outer"]),
                "true swing leg": -np.where(inner, tr["theta_outer"], tr["theta_inner"]),
            },
        )
        pngs["c12_leg_angles.png"] = figures.png_bytes(fig)
        info["c12_window_s"] = [float(t_s[window][0]), float(t_s[window][-1])]
    options = {"auto_gyro_calibration": True, "gyro_gain_scale_inner": 0.5}
    calibrating = registry.create(LEGACY, replace(context, options=options)).run_variables(data.frames)
    cv, ce = calibrating.variables, calibrating.estimates
    nominal_gain = v["GyroGainInner"][0], v["GyroGainOuter"][0]
    shown = int(np.searchsorted(t_s, C13_SECONDS_SHOWN, side="right"))
    k = slice(0, shown, figures.plot_stride(shown).step)
    gain = {"inner": cv["GyroGainInner"][k] / nominal_gain[0], "outer": cv["GyroGainOuter"][k] / nominal_gain[1]}
    offset = {
        "inner": (cv["OffsetGyroInner"][k] - cv["OffsetGyroInner"][0]) * abs(nominal_gain[0]),
        "outer": (cv["OffsetGyroOuter"][k] - cv["OffsetGyroOuter"][0]) * abs(nominal_gain[1]),
    }
    reset = ce["reset_applied"].astype(bool)
    ticks = np.flatnonzero(reset)
    ticks = ticks[ticks > 0]
    agreement = {}
    for leg, stance_code in (("Inner", 1), ("Outer", 0)):
        # The struck foot's leg becomes the stance leg and only its gyro angle is reset (C-2.2.2);
        # integrated minus kinematic is the reset's correction with the sign flipped.
        c = -metrics.reset_corrections(t_s, cv[f"AngleGyro{leg}"], cv[f"AngleRateGyro{leg}"], reset)
        struck = (cv["StanceLeg"][ticks] == stance_code) & (ticks < shown)
        agreement[f"AngleGyro{leg}"] = (t_s[ticks][struck], c[struck])
    fig = figures.gyro_calibration(
        t_s[k], gain, offset,
        "Figure C-13 style: automatic gyro calibration from an inner gain of half its nominal value (walking)",
        heel_strike_error_rad=agreement,
        gain_label="GyroGain / nominal", offset_label="offset change (rad/s)",
    )
    pngs["c13_gyro_calibration.png"] = figures.png_bytes(fig)
    final = {g: float(cv[f"GyroGain{g.title()}"][-1] / nominal_gain[i]) for i, g in enumerate(("inner", "outer"))}
    info.update(c13_options=options, c13_final_gain_over_nominal=final,
                c13_resets=int(np.count_nonzero(ce["reset_applied"])))
    return info, pngs

