"""dmdctrl: image-based model predictive control via dynamic mode decomposition.

A toolbox extension for python-control: identify a low-order
``control.StateSpace`` from image snapshots with DMD with control, analyse its
controllability, and steer the whole field with a sparse-QP MPC.
"""

__version__ = "0.1.0"

from .plant import HeatPlant2D
from .units import celsius_to_scaled, scaled_to_celsius
from .signals import (REFERENCE_FIELDS, constant_field, gaussian_field,
                      random_steps, reference_field, sliced_gaussian_field)
from .dmd import (DEFAULT_ENERGY, DMDcFactors, DMDcModel, UnstableModelWarning,
                  dmdc_factors, fit_dmdc)
from .dmd import StreamingDMDc, StreamingState
from .analysis import (BalancedTruncation, ControllabilityComparison,
                       ControllabilityReport, MinimumEnergyResult,
                       SteadyStateLimit, SymmetricModalSystem,
                       balanced_truncation, compare_controllability,
                       controllability_gramian, controllability_gramian_factor,
                       controllability_report,
                       hankel_singular_values, minimum_energy,
                       observability_gramian, output_controllability_gramian,
                       steady_state_gain, steady_state_limit,
                       symmetric_modal_form)
from .analysis import (balred, gram, hsvd, observability_gramian_factor,
                       upper_cholesky_factor)
from .bounds import ErrorBoundTerms, error_bound_terms
from .systems import LinearSystemView, as_linear_system
from .mpc import (MPC, MPCError, MPCInfeasibleError, MPCSolveInfo, SparseQP,
                  SteadyStateTarget)
from .mpc import MPCProblem, MPCSolverOptions
from .mpc import ConstraintMargins, constraint_margins
from .mpc import create_image_mpc_iosystem
from .proxy import proxy_model, proxy_mpc, sensor_reference
from .closedloop import ClosedLoopResult, closed_loop
from .estimation import KalmanFilter, NoiseEstimate, noise_from_residuals
from .robustness import (ActuatorReport, RobustnessConfig, RobustnessResult,
                         flag_actuators, plot_robustness, run_robustness_study)
from .casestudy import (CaseStudyConfig, CaseStudyResult, ControllerRun,
                        format_table, run_case_study, write_case_study)
from .io import ImageStack, read_images, read_inputs, write_images
from .io import write_simulation
from .plotting import (plot_energy, plot_field, plot_fields, plot_final_fields,
                       plot_inputs, plot_plant_layout, plot_prediction,
                       plot_prediction_error, plot_surface_with_bounds,
                       plot_sweep, plot_tracking_error)

__all__ = [
    "HeatPlant2D", "scaled_to_celsius", "celsius_to_scaled",
    "random_steps", "gaussian_field", "constant_field", "sliced_gaussian_field",
    "reference_field", "REFERENCE_FIELDS",
    "fit_dmdc", "DMDcModel", "UnstableModelWarning", "DEFAULT_ENERGY",
    "dmdc_factors", "DMDcFactors",
    "StreamingDMDc", "StreamingState",
    # systems
    "as_linear_system", "LinearSystemView",
    # analysis
    "SymmetricModalSystem", "symmetric_modal_form", "controllability_gramian",
    "controllability_gramian_factor",
    "observability_gramian", "output_controllability_gramian",
    "observability_gramian_factor",
    "ControllabilityReport", "controllability_report",
    "ControllabilityComparison", "compare_controllability",
    "MinimumEnergyResult", "minimum_energy", "SteadyStateLimit",
    "steady_state_limit", "steady_state_gain", "hankel_singular_values",
    "BalancedTruncation", "balanced_truncation",
    # python-control drop-ins (discrete-time correct)
    "hsvd", "balred", "gram", "upper_cholesky_factor",
    # bounds
    "ErrorBoundTerms", "error_bound_terms",
    # mpc, proxy, closedloop
    "MPC", "MPCSolveInfo", "SteadyStateTarget", "SparseQP", "MPCError",
    "MPCInfeasibleError", "MPCProblem", "MPCSolverOptions",
    "constraint_margins", "ConstraintMargins", "create_image_mpc_iosystem",
    "proxy_model", "proxy_mpc", "sensor_reference",
    "closed_loop", "ClosedLoopResult",
    # estimation
    "KalmanFilter", "NoiseEstimate", "noise_from_residuals",
    # robustness
    "ActuatorReport", "flag_actuators", "RobustnessConfig", "RobustnessResult",
    "run_robustness_study", "plot_robustness",
    # case study
    "CaseStudyConfig", "CaseStudyResult", "ControllerRun", "run_case_study",
    "write_case_study", "format_table",
    # image files
    "ImageStack", "read_images", "write_images", "read_inputs",
    "write_simulation",
    # plotting
    "plot_field", "plot_fields", "plot_plant_layout", "plot_energy",
    "plot_prediction", "plot_prediction_error", "plot_inputs",
    "plot_tracking_error", "plot_sweep", "plot_final_fields",
    "plot_surface_with_bounds",
]
