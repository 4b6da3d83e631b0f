"""Solver settings of the MPM domain: one record, turned into Newton's config and the provenance."""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from typing import Any

__all__ = ["COARSE", "FINE", "REFERENCE", "SolverSettings"]


@dataclass(frozen=True)
class SolverSettings:
    """Every setting of the implicit-MPM run, in SI units.

    Attributes:
        spacing_m: Particle lattice spacing [m]; each particle stands for a cube of this edge.
        voxel_factor: Grid voxel edge over particle spacing (2 gives 8 particles per voxel).
        dt_s: Time step [s]; the implicit solver is stable at any step, accuracy sets it.
        max_iterations: Rheology (Gauss-Seidel) iterations per step.
        tolerance: Rheology residual tolerance.
        strain_basis: Newton strain basis (``"P0"`` piecewise constant per voxel).
        collider_basis: Newton collider basis (``"S2"`` quadratic serendipity).
        velocity_basis: Newton velocity basis (``"Q1"`` trilinear).
        transfer_scheme: ``"apic"`` or ``"pic"`` particle-grid transfer; PIC's numerical dissipation
            lets a granular slump come to rest (APIC keeps it sliding).
        integration_scheme: Newton particle-grid integration: ``"pic"`` (each particle a point) or
            ``"gimp"`` (each particle's cube integrated over the voxels it overlaps; docs/mpm.md).
        critical_fraction: Newton ``critical_fraction``: a voxel filled below this solid fraction
            compacts without carrying pressure (0: off, Newton's default).
        solver: Newton rheology solver name.
        air_drag: Newton's numerical background-air drag.
        collider_velocity_mode: ``"forward"``: the bucket velocity is written with its pose.
        collider_margin_voxels: Newton shape margin of the bucket collider, in voxels: the 3 cm plates
            are thickened by this much on every side so that the grid resolves them (docs/mpm.md: with
            bare 3 cm plates against 0.4 m voxels a scoop loads 0.5 m^3 of 4.4 m^3 swept, with a
            quarter voxel 2.8 m^3). The collider mesh is offset so the thickened inner faces stay
            where the bucket's are (:func:`wam.datagen.mpm.scene.collider_bucket_mesh`).
        collider_keep_cavity: Offset the collider mesh so that, thickened by the margin, the side,
            back and top plates' inner faces lie where the bucket's do (else the margin eats into
            the cavity: about 1 m^3 of the 6 m^3 at a 0.1 m margin).
        settle_speed_m_s: A pile counts as settled when its fastest particle is slower than this.
        max_settle_s: Settling stops after this long even when not at rest [s].
    """

    spacing_m: float = 0.2
    voxel_factor: float = 2.0
    dt_s: float = 1.0 / 30.0
    max_iterations: int = 24
    tolerance: float = 1.0e-4
    strain_basis: str = "P0"
    collider_basis: str = "S2"
    velocity_basis: str = "Q1"
    transfer_scheme: str = "pic"
    integration_scheme: str = "pic"
    critical_fraction: float = 0.0
    solver: str = "gs"
    air_drag: float = 1.0
    collider_velocity_mode: str = "forward"
    collider_margin_voxels: float = 0.25
    collider_keep_cavity: bool = True
    settle_speed_m_s: float = 0.03
    max_settle_s: float = 4.0

    @property
    def voxel_size_m(self) -> float:
        return self.spacing_m * self.voxel_factor

    @property
    def collider_margin_m(self) -> float:
        """Thickening of the bucket collider's plates on every side [m]."""
        return self.collider_margin_voxels * self.voxel_size_m

    def newton_config(self):
        """Newton's ``SolverImplicitMPM.Config`` for these settings."""
        from newton.solvers import SolverImplicitMPM

        cfg = SolverImplicitMPM.Config()
        cfg.voxel_size = float(self.voxel_size_m)
        cfg.max_iterations = int(self.max_iterations)
        cfg.tolerance = float(self.tolerance)
        cfg.strain_basis = self.strain_basis
        cfg.collider_basis = self.collider_basis
        cfg.velocity_basis = self.velocity_basis
        cfg.transfer_scheme = self.transfer_scheme
        cfg.integration_scheme = self.integration_scheme
        cfg.critical_fraction = float(self.critical_fraction)
        cfg.solver = self.solver
        cfg.air_drag = float(self.air_drag)
        cfg.collider_velocity_mode = self.collider_velocity_mode
        cfg.grid_type = "sparse"
        return cfg

    def with_(self, **changes: Any) -> SolverSettings:
        return replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


# Newton's defaults (dt 1/60 s, 250 iterations): the accuracy reference of the cost study.
REFERENCE = SolverSettings(dt_s=1.0 / 60.0, max_iterations=250)
# The CPU default: 0.2 m particles, half the steps and a tenth of the iterations (docs/mpm.md).
COARSE = SolverSettings()
# The GPU dataset: 0.1 m particles.
FINE = SolverSettings(spacing_m=0.1)
