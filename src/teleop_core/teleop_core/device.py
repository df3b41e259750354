"""Parameters of the 1-DOF direct-drive linear motor (thesis 6.1: Faulhaber LM2070, 0.5 µm encoder).

The same dataclass describes the *true* device in the simulator and the *nominal* model (A_n, K_n)
in the controllers; a controller never reads the simulator's true values.
"""

from __future__ import annotations

from dataclasses import dataclass

THESIS_FORCE_LIMIT_N = 11.64
"""Actuator force saturation used throughout the thesis (6.2.4.2), N."""

THESIS_SAMPLE_RATE_HZ = 5000.0
"""Control and acquisition rate of the thesis rig (B&R X20 at 5 kHz, 6.1)."""


@dataclass(frozen=True)
class DeviceParameters:
    """Physical parameters of one linear-motor axis (SI units).

    Defaults are LM2070-like: a 2070 rod motor with its slider, encoder read head and a
    light end effector. K_n is chosen so that the drive's 1.28 A peak current gives the
    thesis' 11.64 N saturation.
    """

    mass_kg: float = 0.40
    """Moving mass A_n (kg); the thesis' nominal plant inertia (4.1)."""
    force_constant_n_per_a: float = 9.1
    """Motor force constant K_n (N/A), eq. (4.2)."""
    force_limit_n: float = THESIS_FORCE_LIMIT_N
    """|K_n i| saturation (N)."""
    coulomb_friction_n: float = 0.35
    """Coulomb friction magnitude (N)."""
    viscous_friction_n_s_per_m: float = 2.0
    """Viscous friction coefficient B (N·s/m), eq. (4.4)."""
    encoder_resolution_m: float = 0.5e-6
    """Encoder quantisation step (m), Renishaw RGH22 (6.1)."""
    position_min_m: float = -0.05
    """Lower end of travel (m)."""
    position_max_m: float = 0.05
    """Upper end of travel (m)."""
    speed_limit_m_s: float = 3.2
    """Maximum speed (m/s): Faulhaber LM 2070 datasheet ("speed max." ≈ 3.2 m/s); an
    assumption for other rods. Bounds plausible velocities (`teleop_core.guards`)."""

    @property
    def current_limit_a(self) -> float:
        """Current saturation implied by the force limit (A)."""
        return self.force_limit_n / self.force_constant_n_per_a


LM2070 = DeviceParameters()
"""The default device of this project."""
