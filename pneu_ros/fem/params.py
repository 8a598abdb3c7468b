"""Parameters of the FEM core; ``config/design.yaml`` section ``fem:`` holds the same defaults."""

from __future__ import annotations

import dataclasses

from ..config import check_ranges
from ..errors import InputError

PD_STRATEGIES = ("identity", "project")


@dataclasses.dataclass(frozen=True)
class FemParams:
    """Newton solver and material-model settings.

    Attributes:
        element: ``"nodal_pressure"`` (the locking-free average-nodal-pressure tet, default),
            ``"nodal_pressure_star"`` or ``"linear"`` (the paper's linear tet, which locks near
            ν = 0.5); see :mod:`pneu_ros.fem.elastic`. The quadratic tets
            (``"quadratic_mean_dilatation"``, ``"quadratic"``, :mod:`pneu_ros.fem.quadratic`)
            serve single forward solves; the optimizer and the chamber stage refuse them.
        lame: ``"paper"`` (λ = E/(3(1-2ν)), paper eq. 1) or ``"standard"`` Lamé λ.
        poisson_ratio: default ν when a caller gives none.
        newton_tolerance: converged when ||force residual on free dofs|| / ||load|| is below it.
        max_newton_iterations: Newton steps per load step before giving up (not converged).
        pd_strategy: ``"identity"`` adds τI to the Hessian until Cholesky succeeds (the
            paper's choice, Nocedal & Wright Alg. 3.3); ``"project"`` first clamps each
            tet's dP/dF eigenvalues at zero, then adds τI only if the pressure term still
            makes the system indefinite.
        shift_initial: first τ as a fraction of the mean |diagonal| of the Hessian.
        shift_growth: factor by which τ grows after each failed factorization.
        max_shift_attempts: factorizations tried per Newton step before giving up.
        armijo: sufficient-decrease constant c1 of the backtracking line search.
        backtrack: step shrink factor of the line search.
        max_line_search_steps: halvings before the step is declared failed.
        max_det_shrink: a trial step is also shortened while it makes some tet's det F smaller
            than this fraction of its value before the step (0 disables). Not in the paper:
            without it a full Newton step far from the solution can crush a few tets almost
            flat, and Newton then crawls (measured on the bending cylinder's third target,
            70k tets: 12 iterations and 18 s without, 5 iterations and 3 s with 1/4). Near the
            solution steps are small and it never binds, so convergence stays quadratic.
        load_steps: pressures (or boundary displacements) are applied in this many equal
            increments, each solved to convergence from the previous one.
        untangle_rounds: rounds of regularized untangling of the Laplacian first guess.
    """

    element: str = "nodal_pressure"
    lame: str = "paper"
    poisson_ratio: float = 0.49
    newton_tolerance: float = 1e-8
    max_newton_iterations: int = 50
    pd_strategy: str = "identity"
    shift_initial: float = 1e-3
    shift_growth: float = 4.0
    max_shift_attempts: int = 40
    armijo: float = 1e-4
    backtrack: float = 0.5
    max_line_search_steps: int = 50
    max_det_shrink: float = 0.25
    load_steps: int = 1
    untangle_rounds: int = 6

    def __post_init__(self) -> None:
        from .elastic import ELEMENTS, QUADRATIC_ELEMENTS

        if self.element not in ELEMENTS + QUADRATIC_ELEMENTS:
            raise InputError(f"fem.element: {self.element!r} is not one of {', '.join(ELEMENTS + QUADRATIC_ELEMENTS)}")
        if self.lame not in ("paper", "standard"):
            raise InputError(f"fem.lame: {self.lame!r} is not one of paper, standard")
        if self.pd_strategy not in PD_STRATEGIES:
            raise InputError(f"fem.pd_strategy: {self.pd_strategy!r} is not one of {', '.join(PD_STRATEGIES)}")
        if not -1.0 < self.poisson_ratio < 0.5:
            raise InputError(f"fem.poisson_ratio: must lie in (-1, 0.5), got {self.poisson_ratio}")
        if not self.newton_tolerance > 0:
            raise InputError(f"fem.newton_tolerance: must be > 0, got {self.newton_tolerance}")
        check_ranges(self, "fem", at_least_one=("max_newton_iterations", "max_shift_attempts",
                                                "max_line_search_steps", "load_steps"))
        if not 0 < self.armijo < 0.5:
            raise InputError(f"fem.armijo: must lie in (0, 0.5), got {self.armijo}")
        if not 0 <= self.max_det_shrink < 1:
            raise InputError(f"fem.max_det_shrink: must lie in [0, 1), got {self.max_det_shrink}")
        if not 0 < self.backtrack < 1:
            raise InputError(f"fem.backtrack: must lie in (0, 1), got {self.backtrack}")
        if not self.shift_growth > 1 or not self.shift_initial > 0:
            raise InputError("fem.shift_growth must be > 1 and fem.shift_initial > 0")
