"""`pentabot scale`: the scaling-law calculator (control size ~ coil moment^(2/7), mass ~ size^3)."""

from __future__ import annotations

import argparse

from pentabot import cli_args as ca
import math

from pentabot.errors import UsageError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options: a preset of the paper's coils or a custom coil, and the reference rig."""
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.epilog = (
        "examples:\n"
        "  pentabot scale --preset lifting-magnet      # the paper's 26.2 kg in (1.1 m)^3\n"
        "  pentabot scale --preset tokamak             # the paper's 3.8e5 kg in (27.3 m)^3\n"
        "  pentabot scale --paper                      # what the paper's numbers imply, both coils\n"
        "  pentabot scale --current 154 --diameter 2.4 --turns 800 --ref-moment 25\n"
    )
    parser.add_argument("--preset", choices=("lifting-magnet", "tokamak"), help="one of the paper's two coils")
    parser.add_argument("--paper", action="store_true", help="print the analysis of the paper's two predictions")
    coil = parser.add_argument_group("large coil (moment = turns * current * area)")
    coil.add_argument("--current", type=ca.number(0, 1e9, lo_open=True, unit="A"), help="coil current, A")
    coil.add_argument("--turns", type=ca.number(0, 1e9, lo_open=True),
                      help="number of turns (default 1, or the preset's)")
    coil.add_argument("--diameter", type=ca.number(0, 1e4, lo_open=True, unit="m"),
                      help="round cross-section diameter, m")
    coil.add_argument("--side", type=ca.number(0, 1e4, lo_open=True, unit="m"), help="square cross-section side, m")
    coil.add_argument("--area", type=ca.number(0, 1e8, lo_open=True, unit="m^2"), help="cross-section area, m^2")
    coil.add_argument("--moment", type=ca.number(0, 1e15, lo_open=True, unit="A m^2"),
                      help="coil dipole moment, A m^2 (instead of turns/current/area)")
    ref = parser.add_argument_group("reference rig (default: the paper's 3D rig)")
    ref.add_argument("--ref-size", type=ca.number(0, 1e4, lo_open=True, unit="m"),
                     help="controlled size (cube side), m (default 0.035)")
    ref.add_argument("--ref-mass", type=ca.number(0, 1e12, lo_open=True, unit="kg"),
                     help="controlled mass, kg (default 0.0008)")
    ref.add_argument("--ref-moment", type=ca.number(0, 1e15, lo_open=True, unit="A m^2"),
                     help="the reference coil's dipole moment, A m^2")
    parser.add_argument(
        "--object",
        choices=("induced", "aligned"),
        default="induced",
        help="induced: paramagnetic object, exponent 2/7 (paper); aligned: permanent magnet, exponent 1/4",
    )


def _fmt_size(size_m: float) -> str:
    return f"{size_m * 100:.3g} cm" if size_m < 1 else f"{size_m:.3g} m"


def _print_paper(exponent: float) -> None:
    from pentabot.sim import scaling

    print("The paper's two predictions (reference: (3.5 cm)^3 cube, 0.8 g; M ~ size^3; size ~ m0^(2/7))")
    checks = scaling.paper_check(exponent)
    for name, c in checks.items():
        claim = scaling.PAPER_CLAIMS[name]
        print(f"  {name}: I = {claim.coil.current_a:g} A, A = {claim.coil.area_m2:.4g} m^2, "
              f"I*A = {c.coil_moment_per_turn_a_m2:.4g} A m^2 per turn")
        print(f"    paper: {claim.mass_kg:.3g} kg in ({claim.size_m:g} m)^3 -> size ratio "
              f"{c.size_ratio_from_mass:.4g} from the mass, {c.size_ratio_from_size:.4g} from the printed size")
        print(f"    implied m0'/m0 = ratio^(7/2) = {c.implied_moment_ratio:.4g}; "
              f"implied reference moment m0 = {c.implied_ref_moment_per_turn_a_m2:.4g} A m^2 x N_{name}")
        p = c.predicted
        print(f"    forward law with m0 = {scaling.PRESET_REF_MOMENT_PER_TURN_A_M2[name]:.3g} A m^2 x N: "
              f"{p.mass_kg:.4g} kg in ({p.size_m:.4g} m)^3 -> {'REPRODUCES' if c.reproduces else 'DIFFERS'}")
    mm = scaling.turn_rule_mismatch(exponent)

    def factor(x: float) -> str:
        return f"{max(x, 1 / x):.3g}x"

    print(f"  one reference moment for both needs N_tokamak / N_lifting = {mm['required_turns_ratio']:.3g}")
    print(f"    equal turns: the two implied m0 differ by {factor(mm['equal_turns'])} -> not consistent")
    print(f"    turns ~ coil height (18.6 m / 0.3 m): they differ by "
          f"{factor(mm['turns_in_proportion_to_height'])} -> not consistent")
    per_amp = scaling.rig_moment_per_amp_from_k(1.3e-7, scaling.PAPER_REF_MASS_KG)
    m0 = 2.0 * per_amp
    print(f"  estimate of the rig's coil: k = 1.3e-7 with a 0.8 g NdFeB ball (Br 1.2 T) -> "
          f"{per_amp:.3g} A m^2/A, m0 = {m0:.3g} A m^2 at 2 A;")
    turns = {n: m0 / c.implied_ref_moment_per_turn_a_m2 for n, c in checks.items()}
    print("    the paper's numbers then need " + ", ".join(f"N = {v:.2g} ({n})" for n, v in turns.items()))


def run(args: argparse.Namespace) -> int:
    from pentabot.sim import scaling

    exponent = scaling.EXPONENTS[args.object]
    if args.paper:
        _print_paper(exponent)
        if args.preset is None and args.current is None and args.moment is None:
            return 0
        print()
    if args.preset:
        ref, coil = scaling.preset(args.preset)
        if args.turns is not None:
            coil = scaling.Coil(coil.name, coil.current_a, coil.area_m2, args.turns, coil.height_m)
        if args.current is not None:
            coil = scaling.Coil(coil.name, args.current, coil.area_m2, coil.turns, coil.height_m)
    else:
        ref = None
        coil = None
    if args.moment is not None:
        moment = args.moment
    elif coil is not None:
        moment = coil.moment_a_m2
    else:
        given = [x for x in (args.diameter, args.side, args.area) if x is not None]
        if args.current is None or len(given) != 1:
            raise UsageError(
                "give a coil: --preset NAME, or --moment A_M2, or --current A with one of "
                "--diameter M / --side M / --area M2 (and --turns N)"
            )
        area = (
            math.pi * (args.diameter / 2) ** 2
            if args.diameter is not None
            else args.side**2 if args.side is not None else args.area
        )
        coil = scaling.Coil("custom", args.current, area, args.turns if args.turns is not None else 1.0)
        moment = coil.moment_a_m2
    if ref is None:
        if args.ref_moment is None:
            raise UsageError(
                "the reference coil's moment is needed for a custom coil: --ref-moment A_M2 "
                "(the paper does not give its own; `pentabot scale --paper` shows what its numbers imply)"
            )
        ref = scaling.ReferenceRig(scaling.PAPER_REF_SIZE_M, scaling.PAPER_REF_MASS_KG, args.ref_moment)
    ref = scaling.ReferenceRig(
        size_m=args.ref_size if args.ref_size is not None else ref.size_m,
        mass_kg=args.ref_mass if args.ref_mass is not None else ref.mass_kg,
        moment_a_m2=args.ref_moment if args.ref_moment is not None else ref.moment_a_m2,
    )
    pred = scaling.predict(ref, moment, exponent)
    expo_txt = "2/7" if args.object == "induced" else "1/4"
    print(
        f"reference rig: {_fmt_size(ref.size_m)} cube, {ref.mass_kg * 1e3:g} g, coil moment {ref.moment_a_m2:.4g} A m^2"
    )
    if coil is not None:
        print(f"coil {coil.name}: {coil.turns:g} turns x {coil.current_a:g} A x {coil.area_m2:.4g} m^2 "
              f"= {moment:.4g} A m^2")
    else:
        print(f"coil moment: {moment:.4g} A m^2")
    print(f"moment ratio m0'/m0 = {pred.moment_ratio:.4g}")
    print(f"control size  r0' = r0 (m0'/m0)^({expo_txt}) = {_fmt_size(pred.size_m)}  (x{pred.size_ratio:.4g})")
    print(f"volume        ({_fmt_size(pred.size_m)})^3 = {pred.volume_m3:.4g} m^3")
    print(f"liftable mass M' = M (r0'/r0)^3 = {pred.mass_kg:.4g} kg")
    if args.preset and args.turns is None and args.current is None and args.ref_size is None \
            and args.ref_mass is None and args.ref_moment is None and args.object == "induced":
        claim = scaling.PAPER_CLAIMS[args.preset]
        ok = (scaling.round_sig(pred.size_m, claim.size_sig) == claim.size_m
              and scaling.round_sig(pred.mass_kg, claim.mass_sig) == claim.mass_kg)
        print(f"paper: {claim.mass_kg:.3g} kg in ({claim.size_m:g} m)^3 -> {'PASS' if ok else 'FAIL'} "
              f"(at the paper's {claim.size_sig} and {claim.mass_sig} significant figures)")
        print("assumption: the reference coil's moment is the one this prediction implies "
              "(the paper does not give it); see `pentabot scale --paper`")
    return 0
