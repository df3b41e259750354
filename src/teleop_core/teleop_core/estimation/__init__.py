"""Environment estimation (thesis ch. 5, DESIGN §4), ROS-free.

Contact models that serve both regression and unilateral rendering (`contact_models`), online
least-squares estimators for Φθ = Y (`rls`), RFOB-threshold contact detection (`detection`) and
the per-sample pipeline that ties them together at the slave (`estimator`).
"""

from teleop_core.estimation.contact_models import (
    CONTACT_MODELS,
    AffineSpringDamper,
    ContactModel,
    HardeningSpring,
    HuntCrossley,
    MassSpringDamper,
    SpringDamper,
    make_contact_model,
)
from teleop_core.estimation.detection import ContactDetector, ContactState
from teleop_core.estimation.estimator import EnvironmentEstimator, make_environment_estimator
from teleop_core.estimation.rls import (
    ESTIMATORS,
    AveragedRLS,
    Estimator,
    RecursiveLeastSquares,
    SlidingWindowLS,
    make_estimator,
)

__all__ = [
    "CONTACT_MODELS",
    "ESTIMATORS",
    "AffineSpringDamper",
    "AveragedRLS",
    "ContactDetector",
    "ContactModel",
    "ContactState",
    "EnvironmentEstimator",
    "Estimator",
    "HardeningSpring",
    "HuntCrossley",
    "MassSpringDamper",
    "RecursiveLeastSquares",
    "SlidingWindowLS",
    "SpringDamper",
    "make_contact_model",
    "make_environment_estimator",
    "make_estimator",
]
