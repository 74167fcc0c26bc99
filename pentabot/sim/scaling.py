"""The paper's scaling law (section V): control size ~ (coil moment)^(2/7), liftable mass ~ size^3.

Derivation (the paper's, made explicit). The object is of a fixed material; its induced moment is
m = chi V B (paramagnetic/soft-ferromagnetic), so the magnetic force is ~ V grad(B.B) and the
acceleration a = (chi/rho) grad(B.B) does not depend on the object's size. A coil of dipole moment
m0 gives B ~ m0 / r^3, hence |a(r)| ~ m0^2 / r^7. The rig can hold and steer the object where the
magnetic acceleration matches gravity plus a control margin, i.e. at a fixed |a|. Two rigs with
moments m0 and m0' reach that same |a| at r0 and r0' with

    m0^2 / r0^7 = m0'^2 / r0'^7   =>   r0' / r0 = (m0' / m0)^(2/7).

Mass. Equal acceleration means the force per unit mass is the same at homologous points, so the
field holds an object of the same material whatever its size: the force balance alone does not
fix the mass. The paper scales the object with the rig (geometric similarity: the object fills the
same fraction of a workspace that is r0' instead of r0 across), so its mass grows with its volume:

    M' = M (r0' / r0)^3 = M (m0' / m0)^(6/7),    V' = (r0')^3  (a cube of side r0').

That is the rule that reproduces both of the paper's numbers exactly (see `paper_check`).

The ball of this project's simulator is a permanent magnet that aligns with the field (energy
-k|B|): its acceleration is ~ grad|B| ~ m0 / r^4, which gives r0' / r0 = (m0'/m0)^(1/4) instead;
`EXPONENTS["aligned"]` offers that variant, the paper's 2/7 stays the default.

What the paper leaves out: its own coil's moment m0 and the large coils' numbers of turns. A coil's
moment is m0' = N I A. `paper_check()` derives what m0/N each of the paper's two predictions
implies and shows that no single reference moment with one turn rule (equal turns, or turns in
proportion to the coil height) reproduces both; see the module's `PRESETS` and `paper_check`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pentabot.errors import UsageError

# Size exponent per object type: r0'/r0 = (m0'/m0)^exponent.
EXPONENTS: dict[str, float] = {
    "induced": 2.0 / 7.0,  # paper: paramagnetic/soft-ferromagnetic object, m = chi V B
    "aligned": 1.0 / 4.0,  # permanent magnet aligned with B (the simulator's ball, U = -k|B|)
}
MASS_SIZE_EXPONENT = 3.0  # mass ~ size^3 (object scaled with the rig, same material)

# The paper's reference rig: the 3D experiments control "3.5 cm^3", read as a cube of side 3.5 cm
# (the SPEC's 35 mm workspace cube), with the 0.8 g ball.
PAPER_REF_SIZE_M = 0.035
PAPER_REF_MASS_KG = 0.8e-3


@dataclass(frozen=True)
class Coil:
    """A large electromagnet: moment = turns * current * cross-section area (A m^2)."""

    name: str
    current_a: float
    area_m2: float
    turns: float = 1.0
    height_m: float | None = None  # given by the paper; does not enter the dipole moment

    @property
    def moment_a_m2(self) -> float:
        """Dipole moment N I A in A m^2."""
        return self.turns * self.current_a * self.area_m2


@dataclass(frozen=True)
class ReferenceRig:
    """The rig whose performance is scaled: controlled size (cube side), mass, coil moment."""

    size_m: float
    mass_kg: float
    moment_a_m2: float


@dataclass(frozen=True)
class Prediction:
    """The scaled rig: moment ratio, size ratio, controlled size (cube side), volume, mass."""

    moment_ratio: float
    size_ratio: float
    size_m: float
    volume_m3: float
    mass_kg: float


@dataclass(frozen=True)
class PaperClaim:
    """One of the paper's two predictions, with its coil (turns unknown: 1 here)."""

    coil: Coil
    size_m: float  # the paper's control size, as printed
    mass_kg: float  # the paper's liftable mass, as printed
    size_sig: int  # significant figures the paper prints the size with
    mass_sig: int


# The paper's two coils (section V). The paper gives current, cross-section and height, not turns.
PAPER_CLAIMS: dict[str, PaperClaim] = {
    "lifting-magnet": PaperClaim(
        coil=Coil("lifting-magnet", current_a=154.0, area_m2=math.pi * 1.2**2, height_m=0.30),
        size_m=1.1,
        mass_kg=26.2,
        size_sig=2,
        mass_sig=3,
    ),
    "tokamak": PaperClaim(
        coil=Coil("tokamak", current_a=75e3, area_m2=10.5**2, height_m=18.6),
        size_m=27.3,
        mass_kg=3.8e5,
        size_sig=3,
        mass_sig=2,
    ),
}

# Presets: each coil with the reference moment per turn that its own paper prediction implies
# (m0/N = N I A / (size ratio)^(7/2), size ratio = 32 and 780, see `paper_check`), rounded to 3
# significant figures. With these the forward law reproduces the paper's numbers; the two values
# differ by 6x, so they are not one rig's moment with equal turns (the paper's inconsistency).
PRESET_REF_MOMENT_PER_TURN_A_M2: dict[str, float] = {
    "lifting-magnet": 3.76e-3,
    "tokamak": 6.24e-4,
}


def _positive(name: str, value: float) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise UsageError(f"{name} must be a positive finite number, got {value!r}")


def size_ratio(moment_ratio: float, exponent: float = EXPONENTS["induced"]) -> float:
    """Control-size ratio r0'/r0 = (m0'/m0)^exponent (2/7 for the paper's induced-moment object)."""
    _positive("moment ratio", moment_ratio)
    return float(moment_ratio**exponent)


def predict(ref: ReferenceRig, moment_a_m2: float, exponent: float = EXPONENTS["induced"]) -> Prediction:
    """Scale `ref` to a coil of dipole moment `moment_a_m2` (A m^2): size, volume and liftable mass."""
    _positive("reference size (m)", ref.size_m)
    _positive("reference mass (kg)", ref.mass_kg)
    _positive("reference coil moment (A m^2)", ref.moment_a_m2)
    _positive("coil moment (A m^2)", moment_a_m2)
    ratio = moment_a_m2 / ref.moment_a_m2
    s = size_ratio(ratio, exponent)
    size = ref.size_m * s
    return Prediction(
        moment_ratio=ratio,
        size_ratio=s,
        size_m=size,
        volume_m3=size**3,
        mass_kg=ref.mass_kg * s**MASS_SIZE_EXPONENT,
    )


def implied_moment_ratio(ref_size_m: float, size_m: float, exponent: float = EXPONENTS["induced"]) -> float:
    """Moment ratio m0'/m0 that turns a control size `ref_size_m` into `size_m` (inverse law)."""
    _positive("reference size (m)", ref_size_m)
    _positive("size (m)", size_m)
    return float((size_m / ref_size_m) ** (1.0 / exponent))


def size_ratio_from_mass(ref_mass_kg: float, mass_kg: float) -> float:
    """Size ratio r0'/r0 implied by a liftable-mass ratio under M ~ size^3."""
    _positive("reference mass (kg)", ref_mass_kg)
    _positive("mass (kg)", mass_kg)
    return float((mass_kg / ref_mass_kg) ** (1.0 / MASS_SIZE_EXPONENT))


def round_sig(x: float, sig: int) -> float:
    """`x` rounded to `sig` significant figures (how the paper prints its numbers)."""
    if x == 0:
        return 0.0
    return round(x, sig - 1 - int(math.floor(math.log10(abs(x)))))


def preset(name: str) -> tuple[ReferenceRig, Coil]:
    """The paper's reference rig and one of its two coils, with the moment that reproduces it."""
    if name not in PAPER_CLAIMS:
        raise UsageError(f"unknown preset {name!r}; choose one of: {', '.join(PAPER_CLAIMS)}")
    coil = PAPER_CLAIMS[name].coil
    ref = ReferenceRig(
        size_m=PAPER_REF_SIZE_M,
        mass_kg=PAPER_REF_MASS_KG,
        moment_a_m2=PRESET_REF_MOMENT_PER_TURN_A_M2[name] * coil.turns,
    )
    return ref, coil


@dataclass(frozen=True)
class ClaimCheck:
    """What one paper prediction implies, and whether the forward law reproduces it."""

    name: str
    coil_moment_per_turn_a_m2: float
    size_ratio_from_mass: float  # (M'/M)^(1/3)
    size_ratio_from_size: float  # r'/r0 from the printed size
    implied_moment_ratio: float  # size_ratio_from_mass^(7/2)
    implied_ref_moment_per_turn_a_m2: float  # N I A / ratio with N = 1
    predicted: Prediction  # forward law with the preset's rounded reference moment
    reproduces: bool  # forward prediction, printed at the paper's precision, equals the paper


def paper_check(exponent: float = EXPONENTS["induced"]) -> dict[str, ClaimCheck]:
    """For each paper prediction: the size ratio, the implied reference moment, and the forward check.

    The mass is the more precise of the paper's two printed numbers, so the size ratio is taken from
    it (r'/r0 = (M'/M)^(1/3); 32.0 and 780); the printed sizes 1.1 m and 27.3 m are that ratio times
    3.5 cm, rounded. The implied reference moment per turn is N I A / ratio^(1/exponent) with N = 1.
    """
    out: dict[str, ClaimCheck] = {}
    for name, claim in PAPER_CLAIMS.items():
        s_mass = size_ratio_from_mass(PAPER_REF_MASS_KG, claim.mass_kg)
        ratio = s_mass ** (1.0 / exponent)
        ref, coil = preset(name)
        pred = predict(ref, coil.moment_a_m2, exponent)
        ok = (
            round_sig(pred.size_m, claim.size_sig) == claim.size_m
            and round_sig(pred.mass_kg, claim.mass_sig) == claim.mass_kg
        )
        out[name] = ClaimCheck(
            name=name,
            coil_moment_per_turn_a_m2=claim.coil.moment_a_m2,
            size_ratio_from_mass=s_mass,
            size_ratio_from_size=claim.size_m / PAPER_REF_SIZE_M,
            implied_moment_ratio=ratio,
            implied_ref_moment_per_turn_a_m2=claim.coil.moment_a_m2 / ratio,
            predicted=pred,
            reproduces=ok,
        )
    return out


def turn_rule_mismatch(exponent: float = EXPONENTS["induced"]) -> dict[str, float]:
    """For turn rules a reader might assume, the factor by which the two implied m0 disagree.

    The paper's two predictions share one reference moment m0 only if N_tokamak / N_lifting equals
    `required`; a rule reproduces both iff its factor is 1.
    """
    chk = paper_check(exponent)
    lift, tok = chk["lifting-magnet"], chk["tokamak"]
    required = lift.implied_ref_moment_per_turn_a_m2 / tok.implied_ref_moment_per_turn_a_m2
    h_lift = PAPER_CLAIMS["lifting-magnet"].coil.height_m or 1.0
    h_tok = PAPER_CLAIMS["tokamak"].coil.height_m or 1.0
    return {
        "required_turns_ratio": required,
        "equal_turns": required / 1.0,
        "turns_in_proportion_to_height": required / (h_tok / h_lift),
    }


MU0_OVER_4PI = 1e-7  # T m / A


def rig_moment_per_amp_from_k(
    k: float, ball_mass_kg: float, ball_density_kg_m3: float = 7500.0, remanence_t: float = 1.2
) -> float:
    """The rig coil's dipole moment per ampere (A m^2 / A) that the simulator's lumped k implies.

    k = (mu0/4pi) * m_ball * (coil moment per ampere), with the ball a magnetized sphere
    m_ball = (Br/mu0) V. This is an estimate (Br of NdFeB ~1.2-1.4 T), used only to turn the
    paper's implied reference moments into numbers of turns.
    """
    for name, v in (("k", k), ("ball mass", ball_mass_kg), ("density", ball_density_kg_m3), ("Br", remanence_t)):
        _positive(name, v)
    m_ball = remanence_t / (4e-7 * math.pi) * (ball_mass_kg / ball_density_kg_m3)
    return k / (MU0_OVER_4PI * m_ball)
