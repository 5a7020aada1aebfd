"""Generate the firmware's vehicle constants from sim_plant/vehicles/*.toml (one source of truth), plus the
on-board GN&C constants from the Python reference: PD gains (satellite_fw.gnc.pd.PDGains), the mixing
matrix pinv([D; L]) and the tuned allocation weights (allocation.py, registry.tuned_weights), the
pseudoinverse cutoff, and the piecewise leg tolerances and force fraction (piecewise.py).

Usage: ``python satellite_fw/tools/gen_vehicle.py OUT.c`` (the Makefile runs it).

Everything comes from ``sim_plant.vehicle.load_vehicle`` (so the derived values,
bilateral pairs, u_max = F_peak * window / T, are the very ones the plant and the
ground use) and the estimator tuning from ``satellite_fw.gnc.estimator``
(the Python twin's defaults). Floats are written with ``repr`` (17 significant
digits): the C doubles equal the Python floats bit for bit. The output defines
``tfr_vehicles[]`` / ``tfr_vehicle_count`` declared in ``include/vehicle.h``.
"""

from __future__ import annotations

import inspect
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from satellite_fw.gnc.allocation import PINV_RCOND, MixingAllocator  # noqa: E402
from satellite_fw.gnc.estimator import estimator_config  # noqa: E402
from satellite_fw.gnc.fdi import FDI, ONSET_TIE_NATS, PAIR_MIN_PERIODS, fit_threshold  # noqa: E402
from satellite_fw.gnc.pd import PDGains  # noqa: E402
from satellite_fw.gnc.piecewise import LegTolerances, PiecewiseController  # noqa: E402
from satellite_fw.gnc.registry import tuned_weights  # noqa: E402
from sim_plant.goal import Tolerances  # noqa: E402
from sim_plant.vehicle import VEHICLE_FILES, load_vehicle  # noqa: E402

MAX_THRUSTERS = 12
FDI_MAX_BUF = 16  # include/fdi.h
FDI_FIT_DOF = 96  # include/vehicle.h TFR_FDI_FIT_DOF: FDI_MAX_BUF x (3 rate + 3 translation components)


def _f(x: float) -> str:
    return repr(float(x))


def _row(vals, n: int = 3) -> str:
    v = [float(x) for x in vals] + [0.0] * (n - len(vals))
    return "{" + ", ".join(_f(x) for x in v) + "}"


def vehicle_c(name: str) -> str:
    v = load_vehicle(name)
    est = estimator_config(v)
    n = v.n_thrusters
    if n > MAX_THRUSTERS:
        raise SystemExit(f"gen_vehicle: {v.source} has {n} thrusters, the firmware holds {MAX_THRUSTERS}")
    dirs = ",\n        ".join(_row(v.directions[i]) for i in range(n))
    torq = ",\n        ".join(_row(v.torques[i]) for i in range(n))
    mix = MixingAllocator(v).M  # (n_pairs, wrench rows): the very matrix the Python allocator uses
    mix_rows = ",\n        ".join(_row(mix[p], 6) for p in range(v.n_pairs))
    fdi = FDI(v)  # the Python reference's tuning and its chi-square threshold
    fc = fdi.cfg
    if max(fc.W, fc.W_iso) > FDI_MAX_BUF:
        raise SystemExit(f"gen_vehicle: FDI windows {fc.W}, {fc.W_iso} exceed FDI_MAX_BUF = {FDI_MAX_BUF}")
    fit = ", ".join(_f(fit_threshold(fc.p_fit, d)) for d in range(FDI_FIT_DOF + 1))
    pos = ", ".join(str(p) for p, _ in v.pairs)
    neg = ", ".join(str(q) for _, q in v.pairs)
    return f"""    {{ /* {v.source.relative_to(ROOT)} */
        .name = "{v.name}", .dof = {v.dof}, .n_thrusters = {n}, .n_pairs = {v.n_pairs},
        .n_axes = {3 if v.dof == 6 else 2}, .state_len = {v.nx}, .wire_vehicle = {1 if v.dof == 6 else 2},
        .mass_kg = {_f(v.mass)}, .inertia_kg_m2 = {_row(v.inertia)},
        .period_s = {_f(v.period)}, .window_s = {_f(v.window)}, .peak_thrust_n = {_f(v.peak_thrust)},
        .on_time_quantum_s = {_f(v.on_time_quantum)}, .min_on_time_s = {_f(v.min_on_time)},
        .u_max_n = {_f(v.u_pair_max)}, .update_factor = {v.update_factor},
        .direction = {{
        {dirs}}},
        .torque_per_n_m = {{
        {torq}}},
        .pair_pos = {{{pos}}}, .pair_neg = {{{neg}}},
        .est_sigma_r_m = {_f(est.sigma_r)}, .est_accel_psd = {_f(est.accel_psd)},
        .est_v0_sigma_m_s = {_f(est.v0_sigma)}, .est_thrust_sigma = {_f(est.thrust_sigma)},
        .est_sigma_att_rad = {_f(est.sigma_att)}, .est_sigma_gyro_rad_s = {_f(est.sigma_gyro)},
        .est_bias_walk = {_f(est.bias_walk)}, .est_bias0_sigma_rad_s = {_f(est.bias0_sigma)},
        .n_gyro = {est.n_gyro},
        .fdi = {{.sigma_gyro = {_f(fc.sigma_gyro)}, .n_gyro = {fc.n_gyro}, .impulse_sigma = {_f(fc.impulse_sigma)},
                .inertia_sigma = {_f(fc.inertia_sigma)}, .W = {fc.W}, .W_iso = {fc.W_iso},
                .threshold = {_f(fdi.threshold)}, .llr = {_f(fc.llr)},
                .llr_quiet = {_f(fc.llr_quiet)}, .rate_limit = {_f(fc.rate_limit)},
                .onset_tie_nats = {_f(ONSET_TIE_NATS)}, .judge_d2 = {_f(fc.judge_d2)},
                .judge_periods = {fc.judge_periods}, .pulse_d2 = {_f(fc.pulse_d2)},
                .pulse_max_s = {_f(fc.pulse_max_s)}, .pulse_gap = {fc.pulse_gap},
                .quiet_speed = {_f(fc.quiet_speed)}, .quiet_rate = {_f(fc.quiet_rate)},
                .quiet_pulse_periods = {fc.quiet_pulse_periods},
                .idle_periods = {fc.idle_periods}, .idle_d2 = {_f(fc.idle_d2)},
                .pairs = {int(fc.pairs)}, .pair_min_periods = {PAIR_MIN_PERIODS},
                .fit_threshold = {{{fit}}}}},
        .est_dist0_sigma_m_s2 = {_f(est.dist0_sigma)}, .est_dist_walk = {_f(est.dist_walk)},
        .mix = {{
        {mix_rows}}},
        .tuned_weights = {_row(tuned_weights(v), 6)},
    }}"""


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print("usage: gen_vehicle.py OUT.c", file=sys.stderr)
        return 2
    body = ",\n".join(vehicle_c(n) for n in sorted(VEHICLE_FILES))
    g = PDGains()
    gains = ", ".join(f".{k} = {_f(getattr(g, k))}" for k in ("wn_pos", "zeta_pos", "period_pos_s", "wn_att",
                                                                 "zeta_att", "period_att_s"))
    tol, band = LegTolerances(), Tolerances()
    pw = {k: p.default for k, p in inspect.signature(PiecewiseController).parameters.items()}
    gnc = (f".pinv_rcond = {_f(PINV_RCOND)}, .leg_attitude_deg = {_f(tol.attitude_deg)}, "
           f".leg_rate_deg_s = {_f(tol.rate_deg_s)}, .leg_position_m = {_f(tol.position_m)}, "
           f".leg_speed_m_s = {_f(tol.speed_m_s)}, .force_fraction = {_f(pw['force_fraction'])}, "
           f".tilt_max_deg = {_f(pw['tilt_max_deg'])}, .gate_deg = {_f(pw['gate_deg'])}, "
           f".v_bias_m_s = {_f(pw['v_bias_m_s'])}, .hold_offset_m = {_f(pw['hold_offset_m'])}, "
           f".hold_deadband_deg = {_f(pw['hold_deadband_deg'])}, .v_cruise_m_s = {_f(pw['v_cruise_m_s'])}, "
           f".hold_deadband_pure_deg = {_f(pw['hold_deadband_pure_deg'])}, "
           f".hold_deadband_m = {_f(pw['hold_deadband_m'])}, "
           f".return_carrot_deg = {_f(pw['return_carrot_deg'])}, .v_margin_m_s = {_f(pw['v_margin_m_s'])}, "
           f".band_position_m = {_f(band.position_m)}, .band_attitude_deg = {_f(band.attitude_deg)}, "
           f".band_speed_m_s = {_f(band.speed_m_s)}, .band_rate_deg_s = {_f(band.rate_deg_s)}")
    text = f"""/* GENERATED by satellite_fw/tools/gen_vehicle.py from sim_plant/vehicles (TOML): do not edit. */
#include "alloc.h"
#include "pd.h"
#include "vehicle.h"

const struct tfr_vehicle tfr_vehicles[] = {{
{body}
}};
const size_t tfr_vehicle_count = sizeof tfr_vehicles / sizeof tfr_vehicles[0];

/* satellite_fw.gnc.pd.PDGains defaults (thesis 6.1.1), for every on-board PD. */
const struct pd_gains tfr_pd_gains = {{{gains}}};

/* allocation.PINV_RCOND, piecewise.LegTolerances and PiecewiseController's defaults. */
const struct gnc_consts tfr_gnc = {{{gnc}}};
"""
    out = Path(argv[1])
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".tmp")
    tmp.write_text(text)
    tmp.replace(out)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
