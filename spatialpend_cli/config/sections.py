"""The config's sections: one pydantic model per YAML section, every key with its unit in its name.

config/loading.py assembles them into Config and handles the files; spatialpend_cli/schema.py is what they
share (unknown keys refused, finite values within range). The sections a batch's runs may differ in
beyond the disturbance are here too: the pushes and the plant mismatch.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import AfterValidator, Field, field_validator, model_validator

from ..control import resolve_controller
from ..schema import Ranged, RangedTuple, Section, Seed, check_input_grid


def _controller_reference(reference: str) -> str:
    resolve_controller(reference)        # ControllerError (a ValueError: one line naming it) if there is none
    return reference.strip()


# simulation.controller, a sweep's controllers: a registered name, or a controller from outside
# (control.registry) as given, so that a worker process resolves it again
ControllerName = Annotated[str, AfterValidator(_controller_reference)]


# The ranges below are what a real rig of this kind could have (a mass from 1 g to 100 kg, a link from
# 10 mm to 2 m, noise within a few orders of the defaults): a value outside is refused naming its key
# before any numerics see it (docs/configuration.md, "Ranges").
LENGTH_MM = (10.0, 2000.0)           # every link length of the mechanism
MASS_KG = (1e-3, 100.0)
INERTIA_KGM2 = (1e-9, 100.0)         # a 1 g, 10 mm link about its centre: 8e-9
TIME_S = 1e6                         # starts, windows, durations: at most about 11 days
TORQUE_MNM = 1e5                     # impulses and pushes: 100 N m


class PushConfig(Section):
    """One push: a torque pulse on the pendulum joints starting at start_s (signed torques)."""

    start_s: Ranged(0, TIME_S, "start of the pulse")
    alpha_mNm: Ranged(-TORQUE_MNM, TORQUE_MNM, "torque on alpha")
    beta_mNm: Ranged(-TORQUE_MNM, TORQUE_MNM, "torque on beta")


MISMATCH_PARAMETERS = ("pendulum_mass", "pendulum_com_distance", "Ipx", "Ipy", "Ipz", "m2", "m3", "m4", "m5",
                       "I2z", "I3z", "I4z", "L2", "L3", "L4")   # dynamics.PARAMETER_NAMES a run's plant may scale


class PlantMismatchConfig(Section):
    """The plant a run integrates: factors in (0, 10] on the model's parameters (`plant`, `mechanism`),
    keyed by name (MISMATCH_PARAMETERS). Controllers are designed on the model. Empty: no mismatch."""

    factors: Annotated[dict[Literal[MISMATCH_PARAMETERS], Ranged(0.1, 10, "factor")],
                       Field(description="factors on the named model parameters; each in [0.1, 10]")]


class MechanismConfig(Section):
    """The PRRRR linkage and its actuator ranges (section 2.1)."""

    L1_mm: Ranged(*LENGTH_MM, "fixed crank pivot A = (L1, 0)")
    L2_mm: Ranged(*LENGTH_MM, "crank (actuated, theta2)")
    L3_mm: Ranged(*LENGTH_MM, "coupler; the pendulum pivot O_j is its midpoint")
    L4_mm: Ranged(*LENGTH_MM, "link from the slider D = (0, s5) to C")
    branch: Literal["positive", "negative"]
    theta2_range_deg: RangedTuple(-360, 360, "crank input range [low, high]")
    theta2_step_deg: Ranged(1e-3, 1000, "crank step of the input grid")
    s5_range_mm: RangedTuple(-2000, 2000, "linear actuator travel [low, high]")
    s5_step_mm: Ranged(1e-3, 1000, "slider step of the input grid")

    @model_validator(mode="after")
    def _steps_fit_ranges(self) -> "MechanismConfig":
        check_input_grid("theta2_step_deg", self.theta2_step_deg, self.theta2_range_deg,
                         "s5_step_mm", self.s5_step_mm, self.s5_range_mm)
        return self


class FrictionConfig(Section):
    """Joint friction of the plant alone (the controllers do not know it); all 0 in the paper's model.

    Coulomb friction is smoothed, c tanh(v / v_s), so the right-hand side stays smooth for RK4.
    """

    theta2_viscous_Nms: Ranged(0, 10, "viscous torque per crank rate")
    theta2_coulomb_Nm: Ranged(0, 10, "Coulomb (dry) torque on the crank")
    s5_viscous_Ns_m: Ranged(0, 1000, "viscous force per slider speed")
    s5_coulomb_N: Ranged(0, 1000, "Coulomb force on the slider")
    pendulum_viscous_Nms: Ranged(0, 1, "viscous torque on each pendulum joint (alpha, beta)")
    coulomb_velocity_scale: Ranged(1e-6, 1, "v_s of tanh(v / v_s), rad/s on theta2 and m/s on s5")


class PlantConfig(Section):
    """Masses and inertias of Table 1 (inertias about the centres of mass, NOTES 'Links')."""

    m2_kg: Ranged(*MASS_KG, "crank")
    m3_kg: Ranged(*MASS_KG, "coupler")
    m4_kg: Ranged(*MASS_KG, "link from the slider")
    m5_kg: Ranged(*MASS_KG, "slider, a point mass at D")
    I2z_kgm2: Ranged(*INERTIA_KGM2, "crank about its centre of mass")
    I3z_kgm2: Ranged(*INERTIA_KGM2, "coupler about its centre of mass")
    I4z_kgm2: Ranged(*INERTIA_KGM2, "link 4 about its centre of mass")
    pendulum_mass_kg: Ranged(*MASS_KG, "pendulum")
    pendulum_length_mm: Ranged(10, 5000, "pendulum")
    pendulum_com_distance_mm: Ranged(1, 5000, "O_j to the pendulum's centre of mass; null: half the length",
                                     optional=True)
    pendulum_Ix_kgm2: Ranged(*INERTIA_KGM2, "pendulum about its body x axis (alpha)")
    pendulum_Iy_kgm2: Ranged(*INERTIA_KGM2, "pendulum about its body y axis (beta)")
    pendulum_Iz_kgm2: Ranged(*INERTIA_KGM2, "pendulum about its long axis")
    pivot_mass_kg: Ranged(0, MASS_KG[1], "lumped mass carried at O_j")
    length_scaling: Literal["uniform_rod", "constant"]
    gravity_m_s2: Ranged(1, 30, "gravity (the Moon's 1.6 to Jupiter's 25)")
    friction: FrictionConfig


class SynthesisConfig(Section):
    """Binary GA of section 2.2 (NOTES item 8: the paper gives none of these numbers)."""

    L1_bounds_mm: RangedTuple(*LENGTH_MM, "the GA's bounds on L1 [low, high]")
    L2_bounds_mm: RangedTuple(*LENGTH_MM, "the GA's bounds on L2 [low, high]")
    L3_bounds_mm: RangedTuple(*LENGTH_MM, "the GA's bounds on L3 [low, high]")
    L4_bounds_mm: RangedTuple(*LENGTH_MM, "the GA's bounds on L4 [low, high]")
    bits_per_gene: Ranged(2, 16, "bits per gene (link length)", number=int)
    population: Ranged(2, 10_000, "designs per generation", number=int)
    generations: Ranged(1, 100_000, "populations evaluated, the initial one included", number=int)
    elite: Ranged(0, 10_000, "best designs copied unchanged (fewer than population)", number=int)
    tournament_size: Ranged(1, 10_000, "designs per selection tournament (at most population)", number=int)
    crossover_rate: Ranged(0, 1, "probability of a crossover per pair")
    mutation_rate: Ranged(0, 1, "probability of a flip per bit")
    weight_W: Ranged(0, 1e6, "W of eq 5")
    region_x_range_mm: RangedTuple(-1e4, 1e4, "prescribed region of eq 5, x [low, high]")
    region_y_range_mm: RangedTuple(-1e4, 1e4, "prescribed region of eq 5, y [low, high]")
    isotropy_unit_mm: Ranged(1e-3, 1e3, "u: eq 5's denominator read as |L3/2 - L2| / u + 1")
    grid_theta2_step_deg: Ranged(1e-3, 1000, "crank step of the GA's input grid over the mechanism ranges")
    grid_s5_step_mm: Ranged(1e-3, 1000, "slider step of the GA's input grid")
    seed: Seed

    @model_validator(mode="after")
    def _elite_fits(self) -> "SynthesisConfig":
        if self.elite >= self.population:
            raise ValueError(f"elite ({self.elite}) must be smaller than population ({self.population})")
        if self.tournament_size > self.population:
            raise ValueError(f"tournament_size ({self.tournament_size}) must be at most population ({self.population})")
        return self


class WorkspaceConfig(Section):
    """Workspace and joint-space maps (Figures 3 and 4) over the mechanism's input grid."""

    near_singular_lci: Ranged(0, 1, "pivot LCI below this: a near-singular pose")
    near_singular_loop_sin: Ranged(0, 1, "|sin(theta3 - theta4)| below this: near the loop's tangent assembly")
    density_bin_mm: Ranged(1e-3, 1000, "square bins of the pivot density (Figure 3)")


class EquilibriumConfig(Section):
    """The upright equilibrium x_e (NOTES reading: theta2 = 90 deg, s5 = 0)."""

    theta2_deg: Ranged(-360, 360, "crank angle at x_e")
    s5_mm: Ranged(-2000, 2000, "slider position at x_e")
    alpha_deg: Ranged(-180, 180, "pendulum angle alpha at x_e")
    beta_deg: Ranged(-180, 180, "pendulum angle beta at x_e")


def _true_as_name(value: Any) -> Any:
    # YAML reads an unquoted `true` as a boolean; the velocity source named "true" means the same
    return "true" if value is True else value


class SensorsConfig(Section):
    """What a rig measures at each control instant: delay, encoder quantisation, rates (docs/rig.md)."""

    delay_samples: Ranged(0, 100, "whole control periods between a measurement and its command", number=int)
    counts_per_rev: Ranged(2, 2**32, "theta2, alpha, beta encoders' counts per revolution; null = exact",
                           optional=True, number=int)
    s5_resolution_um: Ranged(1e-3, 1e4, "slider's linear encoder; null = exact", optional=True)
    velocity_source: Literal["true", "finite_difference", "filtered"]  # rates the full-state laws see
    velocity_cutoff_hz: Ranged(1e-2, 1e6, "first-order low-pass of the filtered finite difference")
    # a mounting or homing error of degrees; beyond 10 deg the upright pendulum reads far outside the linearisation
    encoder_offset_deg: RangedTuple(-10, 10, "zero error of the theta2, alpha, beta encoders (each reads q + offset)",
                                    length=3)

    _velocity_source_name = field_validator("velocity_source", mode="before")(_true_as_name)


class ActuatorsConfig(Section):
    """Actuator dynamics between the command and the effort on the plant (saturation: simulation.*_max)."""

    time_constant_s: Ranged(0, 10, "first-order lag of the effort behind the command; 0 = none")
    tau2_rate_max_Nm_s: Ranged(0, 1e6, "slew-rate limit of the applied torque; null = none", above=True,
                               optional=True)
    f5_rate_max_N_s: Ranged(0, 1e7, "slew-rate limit of the applied force; null = none", above=True, optional=True)


# A run longer than this many RK4 steps is refused: at about 1e6 steps per second on one CPU it
# would take a minute or more (the 45 s long hold at dt = 1e-4 s is 4.5e5 steps).
MAX_STEPS = 5 * 10**7
# A recorded run keeps state, estimate, command and disturbance per sample (22 float64): refused
# when that alone would pass this many bytes, before any memory is taken.
MAX_RECORDED_BYTES = 2**30
RECORDED_BYTES_PER_SAMPLE = 22 * 8


def _gib(n_bytes: float) -> str:
    return f"{n_bytes / 2**30:.3g} GiB"


class SimulationConfig(Section):
    """Closed-loop run settings (section 4)."""

    controller: ControllerName
    dt_s: Ranged(1e-7, 1e-2, "fixed RK4 step")
    duration_s: Ranged(0, TIME_S, "simulated time", above=True)
    control_period_s: Ranged(1e-7, 1, "zero-order hold of the control law")
    fall_angle_deg: Ranged(0, 180, "|alpha| or |beta| beyond this: status fell", above=True)
    settle_tolerance_deg: Ranged(0, 180, "stabilised: both angles within this ...", above=True)
    settle_window_s: Ranged(0, TIME_S, "... over the last this many seconds", above=True)
    tau2_max_Nm: Ranged(0, 1e3, "torque saturation; null = none", above=True, optional=True)
    f5_max_N: Ranged(0, 1e4, "force saturation; null = none", above=True, optional=True)
    record_interval_s: Ranged(1e-7, TIME_S, "time-series sampling of recorded runs (rounded to whole steps)")
    engine: Literal["compiled", "numpy"]  # compiled (numba) closed loop, or the numpy reference engine

    @model_validator(mode="after")
    def _run_fits(self) -> "SimulationConfig":
        steps = self.duration_s / self.dt_s
        if steps > MAX_STEPS:
            raise ValueError(f"duration_s = {self.duration_s:g} s at dt_s = {self.dt_s:g} s is {steps:.3g} RK4 steps; "
                             f"at most {MAX_STEPS:.0e} are allowed (shorten duration_s or raise dt_s)")
        samples = steps / max(1, round(self.record_interval_s / self.dt_s)) + 1
        size = samples * RECORDED_BYTES_PER_SAMPLE
        if size > MAX_RECORDED_BYTES:
            raise ValueError(f"the recorded time series of duration_s = {self.duration_s:g} s every record_interval_s = "
                             f"{self.record_interval_s:g} s would take {_gib(size)}; at most {_gib(MAX_RECORDED_BYTES)} "
                             "per run is allowed (raise record_interval_s or shorten duration_s)")
        return self


EXCITATION_KINDS = ("none", "prbs", "chirp", "multisine")   # sim/excitation.py draws each


class ExcitationConfig(Section):
    """`disturbance.excitation`: a signal added to the command (kind none: off)."""

    kind: Literal[EXCITATION_KINDS]
    tau2_Nm: Ranged(0, 10, "peak amplitude on tau2")
    f5_N: Ranged(0, 100, "peak amplitude on f5")
    band_hz: RangedTuple(0, 1e5, "[f_low, f_high]", above=True)
    start_s: Ranged(0, 1e6, "when it starts")
    duration_s: Ranged(0, 1e6, "how long it plays; null: to the end of the run", above=True, optional=True)
    seed: Seed

    @model_validator(mode="after")
    def _band(self) -> "ExcitationConfig":
        low, high = self.band_hz
        if not 0 < low < high:
            raise ValueError(f"band_hz [{low}, {high}] must satisfy 0 < low < high")
        return self

    @property
    def active(self) -> bool:
        return self.kind != "none" and (self.tau2_Nm > 0 or self.f5_N > 0)


class DisturbanceConfig(Section):
    """Initial tilt, impulsive torque, actuator and measurement noise (section 4, NOTES 5 and 9)."""

    alpha0_deg: Ranged(-180, 180, "initial pendulum tilt alpha")
    beta0_deg: Ranged(-180, 180, "initial pendulum tilt beta")
    impulse_mNm: Ranged(0, TORQUE_MNM, "impulsive torque on a pendulum joint")
    impulse_axis: Literal["alpha", "beta"]
    impulse_start_s: Ranged(0, TIME_S, "start of the impulse")
    impulse_repeat_starts_s: RangedTuple(0, TIME_S, "further starts of the same impulse (Figure 9)", length=None)
    impulse_duration_s: Ranged(1e-6, 10, "duration of the impulse and of each push")
    noise_tau2_Nm: Ranged(0, 10, "actuator noise band +- this on tau2")
    noise_f5_N: Ranged(0, 100, "actuator noise band +- this on f5")
    noise_distribution: Literal["uniform", "gaussian"]
    measurement_noise_angle_deg: Ranged(0, 10, "standard deviation on alpha, beta, theta2")
    measurement_noise_s5_mm: Ranged(0, 100, "standard deviation on s5")
    seed: Seed
    pushes: tuple[PushConfig, ...]   # torque pulses of impulse_duration_s, each with its own torques
    excitation: ExcitationConfig     # identification signal added to the command (sim/excitation.py)


class OutputConfig(Section):
    results_dir: str

    @field_validator("results_dir")
    @classmethod
    def _usable_path(cls, value: str) -> str:
        if any(ord(c) < 32 or ord(c) == 127 for c in value):
            raise ValueError("holds a control character (a NUL, a newline, a tab)")
        if any(len(part.encode()) > 255 for part in value.split("/")):
            raise ValueError("has a part longer than 255 bytes, more than a file system takes")
        return value
