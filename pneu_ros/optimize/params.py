"""Parameters of the material and pressure optimization; ``config/design.yaml`` section ``optimize:``."""

from __future__ import annotations

import dataclasses

from ..config import check_ranges
from ..errors import InputError

INTERPOLATIONS = ("linear", "log-linear")


@dataclasses.dataclass(frozen=True)
class OptimizeParams:
    """Settings of :func:`pneu_ros.optimize.optimize_design` (paper Sec. 5.2).

    Attributes:
        youngs_modulus_soft: E_soft, Pa (a TangoPlus-like soft photopolymer).
        youngs_modulus_stiff: E_stiff, Pa (VeroBlack-like rigid photopolymer, as in the paper).
        poisson_ratio_soft, poisson_ratio_stiff: ν of the two base materials (config/materials.yaml:
            TangoPlus 0.49, VeroBlackPlus 0.40); a blend's ν follows its E between them. The
            paper assumes one ν: set both to it.
        interpolation: ``"linear"`` E = (1-β)E_soft + βE_stiff (the paper) or ``"log-linear"``
            E = E_soft^(1-β) E_stiff^β.
        alpha: weight α of the squared elastic energy term (paper: 0.001).
        initial_beta: β of every group at the start (paper: 0.5).
        max_iterations: Levenberg–Marquardt iteration limit.
        relative_decrease_tolerance: stop when an accepted step lowers the objective by less
            than this fraction.
        gradient_tolerance: stop when ||J^T r||_inf falls below this (dimensionless units).
        initial_damping: first LM damping λ, relative to the Marquardt scaling diag(J^T J).
        damping_floor: lower bound of the Marquardt scaling, as a fraction of the largest
            diagonal entry of J^T J (keeps unknowns with vanishing curvature damped).
        max_rejections: consecutive rejected trial steps before giving up.
        max_logit_step: largest change of any t = logit(β) in one step.
        max_pressure_step: largest change of any scaled pressure p / E_soft in one step
            (the equilibrium of a much larger jump from a warm start rarely converges).
        probe_pressure: when every pressure is 0 (the start), linearize at this scaled
            pressure p / E_soft instead: at rest the shape does not depend on β (0: off).
        logit_bound: bound T on |t|: β stays within [sigmoid(-T), sigmoid(T)] (T = 11: 1.67e-5);
            beyond it the sigmoid is flat and the variable only stalls the iteration.
        trial_newton_iterations: Newton budget of a trial step's warm-started equilibrium; a
            trial that needs more is rejected as too long a step (the damping then grows). At
            most ``fem.max_newton_iterations``.
        max_pressure: upper bound on every designed gauge pressure, Pa (0: none, as in the
            paper). Set it to what the rig's supply delivers, or the design may ask for more.
        full_space_groups: N, clusters of the full-space baseline (paper Sec. 8: 1862).
        seed: random seed (surface sampling, k-means).
        hausdorff_samples: points sampled per surface for the Hausdorff distance, besides the
            vertices (the final figure).
        progress_hausdorff_samples: the same for the per-iteration log and progress (cheaper).
        reuse_newton_factorization: use the equilibrium solve's last Newton factorization for
            the Jacobian instead of factorizing again at the equilibrium (see problem.py).
        palette_aware: after the continuous optimum, snap the frame groups onto the printer's
            palette progressively and re-optimize the rest (:mod:`pneu_ros.optimize.snapping`);
            False: hand the continuous design to fabrication, which takes the nearest entry (the
            paper).
        palette_rounds: rounds of the progressive snapping (a fraction k/rounds of the groups
            is on the palette after round k).
        palette_iterations: Levenberg–Marquardt iterations per round, at most.
        palette_rounding: how a snapped group picks its entry: ``"nearest"`` the nearest in log
            E, or ``"model"`` the one below or above it that the Gauss–Newton model prefers with
            every other unknown re-optimized.
        safety_factor: the factor the strength report asks between each material's limits
            (elongation and tensile strength at break) and the largest stretch and stress.
        strength_limit: penalize, in the objective, every tet stretched beyond what its
            material's limits allow at ``safety_factor`` (:class:`pneu_ros.optimize.strength.StretchLimit`);
            False: the paper's objective, strength only reported.
        strength_weight: w of that penalty, Σ_tets w (v/V) (u - 1)² over tets using u > 1 of
            their allowed strain (v/V the tet's share of the volume).
        target_processes: worker processes that solve a design's targets side by side
            (:mod:`pneu_ros.optimize.target_workers`); 0: one per target up to the cores, for
            meshes of at least ``parallel_min_tets`` tets; 1: every target in this process.
        parallel_min_tets: the smallest mesh for which ``target_processes: 0`` starts workers.
        trial_newton_tolerance: relative force residual at which a trial step's warm-started
            equilibrium counts as solved (looser than fem.newton_tolerance: a trial only has to
            be accurate enough to compare objectives; the final state is re-solved tightly).
    """

    youngs_modulus_soft: float = 1.01e6
    youngs_modulus_stiff: float = 2.5e9
    poisson_ratio_soft: float = 0.49
    poisson_ratio_stiff: float = 0.40
    interpolation: str = "linear"
    alpha: float = 0.001
    initial_beta: float = 0.5
    max_iterations: int = 100
    relative_decrease_tolerance: float = 1e-3
    gradient_tolerance: float = 1e-12
    initial_damping: float = 1e-3
    damping_floor: float = 1e-4
    max_rejections: int = 12
    max_logit_step: float = 4.0
    max_pressure_step: float = 0.2
    probe_pressure: float = 0.1
    logit_bound: float = 11.0
    trial_newton_iterations: int = 50
    max_pressure: float = 0.0
    full_space_groups: int = 1862
    seed: int = 0
    hausdorff_samples: int = 20000
    progress_hausdorff_samples: int = 4000
    reuse_newton_factorization: bool = True
    trial_newton_tolerance: float = 1e-5
    palette_aware: bool = True
    palette_rounds: int = 3
    palette_iterations: int = 5
    palette_rounding: str = "nearest"
    safety_factor: float = 2.0
    strength_limit: bool = True
    strength_weight: float = 1.0
    target_processes: int = 0
    parallel_min_tets: int = 5000

    def __post_init__(self) -> None:
        if not 0 < self.youngs_modulus_soft < self.youngs_modulus_stiff:
            raise InputError(f"optimize.youngs_modulus_soft/stiff: need 0 < E_soft < E_stiff, got "
                             f"{self.youngs_modulus_soft} and {self.youngs_modulus_stiff}")
        for name in ("poisson_ratio_soft", "poisson_ratio_stiff"):
            if not -1.0 < getattr(self, name) < 0.5:
                raise InputError(f"optimize.{name}: must lie in (-1, 0.5), got {getattr(self, name)}")
        if self.interpolation not in INTERPOLATIONS:
            raise InputError(f"optimize.interpolation: {self.interpolation!r} is not one of "
                             f"{', '.join(INTERPOLATIONS)}")
        if self.palette_rounding not in ("model", "nearest"):
            raise InputError(f"optimize.palette_rounding: {self.palette_rounding!r} is not one of model, nearest")
        if not 0 < self.initial_beta < 1:
            raise InputError(f"optimize.initial_beta: must lie in (0, 1), got {self.initial_beta}")
        check_ranges(self, "optimize",
                     at_least_one=("max_iterations", "max_rejections", "full_space_groups", "hausdorff_samples",
                                   "trial_newton_iterations", "progress_hausdorff_samples", "palette_rounds",
                                   "palette_iterations"),
                     positive=("relative_decrease_tolerance", "gradient_tolerance", "initial_damping",
                               "max_logit_step", "damping_floor", "max_pressure_step", "logit_bound",
                               "trial_newton_tolerance", "safety_factor"),
                     non_negative=("alpha", "probe_pressure", "max_pressure", "strength_weight", "target_processes",
                                   "parallel_min_tets"))
