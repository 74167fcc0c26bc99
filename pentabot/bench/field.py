"""`pentabot bench field`: how far the point dipole and the simulator's finite-coil series are
from the finite coil's exact field (Biot-Savart over its windings, pentabot.model.coil_field),
in force on the ball over the workspace, the batched force kernel's time for both models, and
what a controller's allocation pays for one ball: the field evaluation at the ball (once per
period) and each force Jacobian about a set of currents from it, against a fresh evaluation."""

from __future__ import annotations

import argparse
import time

from pentabot import cli_args as ca


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Options of `pentabot bench field`."""
    p.add_argument("--scenario", nargs="+", default=["2d", "3d"], type=ca.SCENARIO, help="scenarios (default: 2d 3d)")
    p.add_argument("--points", type=ca.integer(2, 50), default=7, help="grid points per workspace axis (default 7)")
    p.add_argument(
        "--n", type=ca.integer(1, 65536), default=4096, help="batch size of the kernel timing (default 4096)"
    )
    p.add_argument(
        "--repeats",
        type=ca.integer(1, 1000),
        default=5,
        help="timed repeats of 100 kernel calls; the median is reported",
    )


def exact_force(pos_m, currents_a, scenario, h_m: float = 1e-6):
    """F = k grad |B| with B the exact finite-coil field (central differences), N, (P, D)."""
    import numpy as np

    from pentabot.model.coil_field import solenoid_field

    shape = scenario.field_model.shape

    def b_norm(p):
        total = 0.0
        for i in range(scenario.n_coils):
            total = total + currents_a[:, i : i + 1] * scenario.coil_k_scale[i] * solenoid_field(
                p, scenario.coil_centers_m[i], scenario.coil_axes[i], shape
            )
        return np.linalg.norm(total, axis=1)

    out = np.zeros_like(pos_m)
    for j in range(scenario.dim):
        e = np.zeros(scenario.dim)
        e[j] = h_m
        out[:, j] = scenario.k * (b_norm(pos_m + e) - b_norm(pos_m - e)) / (2 * h_m)
    return out


def force_errors(scenario, points: int):
    """Relative force errors (dipole, series) against the exact coil at the hold currents over a grid."""
    import numpy as np

    from pentabot.model import field

    lo_hi = zip(scenario.workspace_lo_m, scenario.workspace_hi_m, strict=True)
    axes = [np.linspace(lo, hi, points) for lo, hi in lo_hi]
    pos = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, scenario.dim)
    dipole = scenario.with_overrides(field_model__model="dipole")
    finite = scenario.with_overrides(field_model__model="finite")
    cur, _ = field.hold_currents(pos, dipole)
    exact = exact_force(pos, cur, finite)
    norm = np.linalg.norm(exact, axis=1)
    err_d = np.linalg.norm(field.magnetic_force(pos, cur, dipole) - exact, axis=1) / norm
    err_s = np.linalg.norm(field.magnetic_force(pos, cur, finite) - exact, axis=1) / norm
    return err_d, err_s


def kernel_time_us(scenario, n: int, repeats: int) -> float:
    """Median time of one batched force call (float32, N envs), microseconds."""
    import numpy as np

    from pentabot.model.field import ForceKernel

    kern = ForceKernel(scenario.coil_centers_m, scenario.coil_axes, scenario.k, n, np.float32, coef=scenario.field_coef)
    pos = np.ascontiguousarray(np.tile(scenario.workspace_center_m[:, None], (1, n)), dtype=np.float32)
    cur = np.ascontiguousarray(np.tile(scenario.polarity[:, None] * 0.5, (1, n)), dtype=np.float32)
    out = np.zeros((scenario.dim, n), np.float32)
    times = []
    for _ in range(repeats):
        t0 = time.process_time()
        for _ in range(100):
            kern.force(pos, cur, out)
        times.append((time.process_time() - t0) / 100)
    return float(np.median(times) * 1e6)


def one_ball_times_us(scenario, repeats: int) -> tuple[float, float, float]:
    """Median wall time, µs, of: the coils' fields at one ball position (field.CoilFieldAt, once
    per control period), one force Jacobian from it (per Gauss-Newton iterate), and one fresh
    field.force_current_jacobian for one ball (both, as the allocation paid per iterate before)."""
    import numpy as np

    from pentabot.model import field

    pos = np.asarray(scenario.workspace_center_m, float)[None, :]
    cur = np.asarray(scenario.polarity, float) * 0.5
    at = field.CoilFieldAt(pos, scenario)
    calls = (lambda: field.CoilFieldAt(pos, scenario), lambda: at.current_jacobian(cur),
             lambda: field.force_current_jacobian(pos, cur[None, :], scenario))
    out = []
    for call in calls:
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            for _ in range(100):
                call()
            times.append((time.perf_counter() - t0) / 100)
        out.append(float(np.median(times) * 1e6))
    return out[0], out[1], out[2]


def run(args: argparse.Namespace) -> int:
    import os

    import numpy as np

    from pentabot.model.scenario import load_scenario

    print(
        f"field fidelity: force on the ball at the dipole's hold currents over a {args.points}^D workspace grid, "
        "against the exact finite coil (Biot-Savart, winding from [field]); kernel time per CPU-s, "
        f"load {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs"
    )
    print(
        f"{'scenario':<10} {'dipole err median':>18} {'max':>8} {'series err median':>18} {'max':>8} "
        f"{'kernel dipole us':>17} {'finite us':>10} {'ratio':>6}"
    )
    for name in args.scenario:
        s = load_scenario(name)
        err_d, err_s = force_errors(s, args.points)
        t_d = kernel_time_us(s.with_overrides(field_model__model="dipole"), args.n, args.repeats)
        t_f = kernel_time_us(s.with_overrides(field_model__model="finite"), args.n, args.repeats)
        print(
            f"{s.name:<10} {np.median(err_d) * 100:>17.1f}% {err_d.max() * 100:>7.1f}% "
            f"{np.median(err_s) * 100:>17.2f}% {err_s.max() * 100:>7.2f}% {t_d:>17.0f} {t_f:>10.0f} "
            f"{t_f / t_d:>6.2f}"
        )
    print("one ball, as a controller's allocation calls it (wall us, median of the repeats):")
    print(f"{'scenario':<10} {'fields at the ball':>19} {'Jacobian from them':>19} {'fresh Jacobian':>15}")
    for name in args.scenario:
        s = load_scenario(name)
        t_at, t_jac, t_fresh = one_ball_times_us(s, args.repeats)
        print(f"{s.name:<10} {t_at:>19.0f} {t_jac:>19.0f} {t_fresh:>15.0f}")
    return 0
