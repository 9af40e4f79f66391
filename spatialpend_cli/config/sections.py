"""The config's sections: one pydantic model per YAML section, every key with its unit in its name.

config/loading.py assembles them into Config and handles the files; spatialpend_cli/schema.py is what they
share (unknown keys refused, finite values within range). The sections a batch's runs may differ in
beyond the disturbance are here too: the pushes and the plant mismatch.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import AfterValidator, Field, field_validator, model_validator

from ..control import resolve_controller
from ..schema import NonNegativeFloat, Pair, PositiveFloat, Section, check_input_grid


def _controller_reference(reference: str) -> str:
    resolve_controller(reference)        # ControllerError (a ValueError: one line naming it) if there is none
    return reference.strip()


# simulation.controller, a sweep's controllers: a registered name, or a controller from outside
# (control.registry) as given, so that a worker process resolves it again
ControllerName = Annotated[str, AfterValidator(_controller_reference)]


class PushConfig(Section):
    """One push: a torque pulse on the pendulum joints starting at start_s (signed torques)."""

    start_s: NonNegativeFloat
    alpha_mNm: float
    beta_mNm: float


MISMATCH_PARAMETERS = ("pendulum_mass", "pendulum_com_distance", "Ipx", "Ipy", "Ipz", "m2", "m3", "m4", "m5",
                       "I2z", "I3z", "I4z", "L2", "L3", "L4")   # dynamics.PARAMETER_NAMES a run's plant may scale


class PlantMismatchConfig(Section):
    """The plant a run integrates: factors in (0, 10] on the model's parameters (`plant`, `mechanism`),
    keyed by name (MISMATCH_PARAMETERS). Controllers are designed on the model. Empty: no mismatch."""

    factors: dict[Literal[MISMATCH_PARAMETERS], Annotated[float, Field(gt=0, le=10)]]


class MechanismConfig(Section):
    """The PRRRR linkage and its actuator ranges (section 2.1)."""

    L1_mm: PositiveFloat
    L2_mm: PositiveFloat
    L3_mm: PositiveFloat
    L4_mm: PositiveFloat
    branch: Literal["positive", "negative"]
    theta2_range_deg: Pair
    theta2_step_deg: PositiveFloat
    s5_range_mm: Pair
    s5_step_mm: PositiveFloat

    @model_validator(mode="after")
    def _steps_fit_ranges(self) -> "MechanismConfig":
        check_input_grid("theta2_step_deg", self.theta2_step_deg, self.theta2_range_deg,
                         "s5_step_mm", self.s5_step_mm, self.s5_range_mm)
        return self


class FrictionConfig(Section):
    """Joint friction of the plant alone (the controllers do not know it); all 0 in the paper's model.

    Coulomb friction is smoothed, c tanh(v / v_s), so the right-hand side stays smooth for RK4.
    """

    theta2_viscous_Nms: NonNegativeFloat
    theta2_coulomb_Nm: NonNegativeFloat
    s5_viscous_Ns_m: NonNegativeFloat
    s5_coulomb_N: NonNegativeFloat
    pendulum_viscous_Nms: NonNegativeFloat    # on alpha and on beta
    coulomb_velocity_scale: PositiveFloat     # v_s of tanh(v / v_s), rad/s on theta2 and m/s on s5


class PlantConfig(Section):
    """Masses and inertias of Table 1 (inertias about the centres of mass, NOTES 'Links')."""

    m2_kg: PositiveFloat
    m3_kg: PositiveFloat
    m4_kg: PositiveFloat
    m5_kg: PositiveFloat
    I2z_kgm2: PositiveFloat
    I3z_kgm2: PositiveFloat
    I4z_kgm2: PositiveFloat
    pendulum_mass_kg: PositiveFloat
    pendulum_length_mm: PositiveFloat
    pendulum_com_distance_mm: PositiveFloat | None
    pendulum_Ix_kgm2: PositiveFloat
    pendulum_Iy_kgm2: PositiveFloat
    pendulum_Iz_kgm2: PositiveFloat
    pivot_mass_kg: NonNegativeFloat
    length_scaling: Literal["uniform_rod", "constant"]
    gravity_m_s2: PositiveFloat
    friction: FrictionConfig


class SynthesisConfig(Section):
    """Binary GA of section 2.2 (NOTES item 8: the paper gives none of these numbers)."""

    L1_bounds_mm: Pair
    L2_bounds_mm: Pair
    L3_bounds_mm: Pair
    L4_bounds_mm: Pair
    bits_per_gene: Annotated[int, Field(ge=2, le=16)]
    population: Annotated[int, Field(ge=2, le=10_000)]
    generations: Annotated[int, Field(ge=1, le=100_000)]
    elite: Annotated[int, Field(ge=0)]
    tournament_size: Annotated[int, Field(ge=1)]
    crossover_rate: Annotated[float, Field(ge=0, le=1)]
    mutation_rate: Annotated[float, Field(ge=0, le=1)]
    weight_W: NonNegativeFloat
    region_x_range_mm: Pair
    region_y_range_mm: Pair
    isotropy_unit_mm: PositiveFloat   # u: eq 5's denominator read as |L3/2 - L2| / u + 1
    grid_theta2_step_deg: PositiveFloat  # the GA's input grid over the mechanism ranges
    grid_s5_step_mm: PositiveFloat
    seed: Annotated[int, Field(ge=0)]   # numpy's SeedSequence takes non-negative seeds

    @model_validator(mode="after")
    def _elite_fits(self) -> "SynthesisConfig":
        if self.elite >= self.population:
            raise ValueError(f"elite ({self.elite}) must be smaller than population ({self.population})")
        if self.tournament_size > self.population:
            raise ValueError(f"tournament_size ({self.tournament_size}) must be at most population ({self.population})")
        return self


class WorkspaceConfig(Section):
    """Workspace and joint-space maps (Figures 3 and 4) over the mechanism's input grid."""

    near_singular_lci: Annotated[float, Field(ge=0, le=1)]  # LCI below this: near-singular pivot
    near_singular_loop_sin: Annotated[float, Field(ge=0, le=1)]  # |sin(theta3 - theta4)| below this
    density_bin_mm: PositiveFloat   # square bins of the pivot density (Figure 3)


class EquilibriumConfig(Section):
    """The upright equilibrium x_e (NOTES reading: theta2 = 90 deg, s5 = 0)."""

    theta2_deg: Annotated[float, Field(ge=-360, le=360)]
    s5_mm: float
    alpha_deg: Annotated[float, Field(ge=-180, le=180)]
    beta_deg: Annotated[float, Field(ge=-180, le=180)]


def _true_as_name(value: Any) -> Any:
    # YAML reads an unquoted `true` as a boolean; the velocity source named "true" means the same
    return "true" if value is True else value


class SensorsConfig(Section):
    """What a rig measures at each control instant: delay, encoder quantisation, rates (docs/rig.md)."""

    delay_samples: Annotated[int, Field(ge=0, le=1000)]   # whole control periods between a measurement and its command
    counts_per_rev: Annotated[int, Field(ge=2)] | None    # theta2, alpha, beta encoders; null = exact
    s5_resolution_um: PositiveFloat | None                # slider's linear encoder; null = exact
    velocity_source: Literal["true", "finite_difference", "filtered"]  # rates the full-state laws see
    velocity_cutoff_hz: PositiveFloat            # first-order low-pass of the filtered finite difference
    encoder_offset_deg: tuple[float, float, float]   # zero error of the theta2, alpha, beta encoders (reads q + offset)

    _velocity_source_name = field_validator("velocity_source", mode="before")(_true_as_name)


class ActuatorsConfig(Section):
    """Actuator dynamics between the command and the effort on the plant (saturation: simulation.*_max)."""

    time_constant_s: NonNegativeFloat            # first-order lag of the effort behind the command; 0 = none
    tau2_rate_max_Nm_s: PositiveFloat | None     # slew-rate limit of the applied command; null = none
    f5_rate_max_N_s: PositiveFloat | None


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
    dt_s: PositiveFloat
    duration_s: PositiveFloat
    control_period_s: PositiveFloat
    fall_angle_deg: PositiveFloat
    settle_tolerance_deg: PositiveFloat
    settle_window_s: PositiveFloat
    tau2_max_Nm: PositiveFloat | None
    f5_max_N: PositiveFloat | None
    record_interval_s: PositiveFloat  # time-series sampling of recorded runs (rounded to whole steps)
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
    tau2_Nm: NonNegativeFloat            # peak amplitude on tau2
    f5_N: NonNegativeFloat               # peak amplitude on f5
    band_hz: Pair                        # [f_low, f_high]
    start_s: NonNegativeFloat
    duration_s: PositiveFloat | None     # null: to the end of the run
    seed: Annotated[int, Field(ge=0)]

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

    alpha0_deg: Annotated[float, Field(ge=-180, le=180)]
    beta0_deg: Annotated[float, Field(ge=-180, le=180)]
    impulse_mNm: NonNegativeFloat
    impulse_axis: Literal["alpha", "beta"]
    impulse_start_s: NonNegativeFloat
    impulse_repeat_starts_s: tuple[NonNegativeFloat, ...]  # further starts of the same impulse (Figure 9)
    impulse_duration_s: PositiveFloat
    noise_tau2_Nm: NonNegativeFloat
    noise_f5_N: NonNegativeFloat
    noise_distribution: Literal["uniform", "gaussian"]
    measurement_noise_angle_deg: NonNegativeFloat
    measurement_noise_s5_mm: NonNegativeFloat
    seed: Annotated[int, Field(ge=0)]   # numpy's SeedSequence takes non-negative seeds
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
