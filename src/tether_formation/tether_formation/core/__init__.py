"""ROS-free core: model, scaling, coordinate maps, tension law, integration, profiles."""

from .control_law import LawOutput, REFERENCE_K1, REFERENCE_K2, SingularGeometryError, TensionLaw
from .integrator import HeldTensionIntegrator
from .model import FormationModel, mass_fractions
from .safety import PhysicalLimits, state_violations, tension_violations
from .scaling import orbit_rate, Scaling
from .state import (
    boundary_from_state, joint_arrays, JOINT_NAMES, lambda_3, relative_angle,
    state_from_boundary, state_from_joint_arrays, TETHER_NAMES, theta_rel_for_lambda_3,
    wrap_angle,
)
from .trajectory import LengthProfile, parse_length_trajectory, TrajectoryError

__all__ = [
    'boundary_from_state', 'FormationModel', 'HeldTensionIntegrator', 'JOINT_NAMES',
    'joint_arrays', 'lambda_3', 'LawOutput', 'LengthProfile', 'mass_fractions', 'orbit_rate',
    'parse_length_trajectory', 'PhysicalLimits', 'REFERENCE_K1', 'REFERENCE_K2',
    'relative_angle', 'Scaling', 'SingularGeometryError', 'state_from_boundary',
    'state_from_joint_arrays', 'state_violations', 'tension_violations', 'TensionLaw',
    'TETHER_NAMES', 'theta_rel_for_lambda_3', 'TrajectoryError', 'wrap_angle',
]
