"""Contact-state estimation (Eqs. 21-25) and insertion: geometry, wrench model, contact
detection, the six states, the estimator, the Fig. 11 Monte Carlo study and the planner."""

from .errors import (
    ContactError, ContactGeometryError, InfeasibleWrenchError,
)
from .geometry import (
    ObjectGeometry, SiteGeometry, InsertionGeometry, Pose, SITE_FACES, OBJECT_FACES, paper_geometry,
    relative_pose, world_pose,
)
from .wrench import (
    Contact, WrenchReading, NoiseModel, forward_wrench, equilibrium_residual, wrench_to_object,
    combine_wrenches,
)
from .detection import (
    GeometricContact, detect_contacts, overlaps,
)
from .states import (
    ContactState, STATE_LABELS, state_normals_world, classify_contacts, configure_state,
)
from .estimator import (
    ContactEstimate, estimate_contact,
)
from .montecarlo import (
    LocationStudy, location_error_study, location_error, draw_single_contact, DEFAULT_NOISE_LEVELS,
)
from .planner import (
    PlannerParams, PlanStep, QuasiStaticRun, InsertionStudy, least_resistance_direction,
    goal_increment, update_correction, planner_step, quasi_static_step, simulate_insertion,
    insertion_study,
)

__all__ = [
    'ContactError', 'ContactGeometryError', 'InfeasibleWrenchError', 'ObjectGeometry',
    'SiteGeometry', 'InsertionGeometry', 'Pose', 'SITE_FACES', 'OBJECT_FACES', 'paper_geometry',
    'relative_pose', 'world_pose', 'Contact', 'WrenchReading', 'NoiseModel', 'forward_wrench',
    'equilibrium_residual', 'wrench_to_object', 'combine_wrenches', 'GeometricContact',
    'detect_contacts', 'overlaps', 'ContactState', 'STATE_LABELS', 'state_normals_world',
    'classify_contacts', 'configure_state', 'ContactEstimate', 'estimate_contact', 'LocationStudy',
    'location_error_study', 'location_error', 'draw_single_contact', 'DEFAULT_NOISE_LEVELS',
    'PlannerParams', 'PlanStep', 'QuasiStaticRun', 'InsertionStudy', 'least_resistance_direction',
    'goal_increment', 'update_correction', 'planner_step', 'quasi_static_step',
    'simulate_insertion', 'insertion_study',
]
