"""CASL: Credit Assignment Safety Learning.

Learn a safety value function ``h(x)`` (``h >= 0`` safe) from a person's own demonstrations,
failed ones included, assign the blame of each failure to the samples that caused it, and keep the
person out of ``{h < 0}`` with a real-time control-barrier safety filter.

    >>> import casl
    >>> dataset = casl.paper_dataset(seed=0)
    >>> result = casl.fit(dataset, casl.FitConfig())
    >>> result.model.h([[0.5, 0.4]])[0] < 0   # the obstacle's centre, never visited
    True
"""

from casl.demonstrations import Dataset, Demonstration, load_dataset
from casl.drivers import scripted_dataset, scripted_runs
from casl.dynamics import ControlAffine, SingleIntegrator, Unicycle, make_dynamics
from casl.errors import (
    CaslError,
    FitError,
    InvalidConfig,
    InvalidDemonstration,
    InvalidFile,
    InvalidModel,
    InvalidProfileName,
    InvalidWorld,
    NoSuggestion,
    PinRequired,
    ProfileExists,
    ProfileLocked,
    ProfileNotFound,
    RunNotFound,
    SessionNotFound,
    SimulationDone,
    StorageError,
    WorldMismatch,
    WrongPin,
)
from casl.filter import FilterConfig, FilterResult, SafetyFilter
from casl.learner import CreditAssignment, FitConfig, FitResult, credit_of, fit, fit_config_for
from casl.model import SafetyModel, load_model
from casl.rewards import (
    RewardConfig,
    RunReward,
    clearance_reward,
    ranking_rewards,
    rating_rewards,
    rewards_from_ratings,
)
from casl.scenarios import PaperScenario, paper_dataset
from casl.sim import Simulator, StepResult, WheelchairConfig
from casl.storage import ProfileInfo, ProfileStore, Store, StoredModel, StoredRun, default_db_path
from casl.suggest import Region, Suggestion, suggest
from casl.uncertainty import Uncertainty, uncertainty, uncertainty_of
from casl.verification import Margins, Verification, VerifyConfig, margins, verify
from casl.world import Pose, World, list_worlds

__version__ = "0.1.0"

__all__ = [
    "CaslError",
    "ControlAffine",
    "CreditAssignment",
    "Dataset",
    "Demonstration",
    "FilterConfig",
    "FilterResult",
    "FitConfig",
    "FitError",
    "FitResult",
    "InvalidConfig",
    "InvalidDemonstration",
    "InvalidFile",
    "InvalidModel",
    "InvalidProfileName",
    "InvalidWorld",
    "Margins",
    "NoSuggestion",
    "PaperScenario",
    "PinRequired",
    "Pose",
    "ProfileExists",
    "ProfileInfo",
    "ProfileLocked",
    "ProfileNotFound",
    "ProfileStore",
    "Region",
    "RewardConfig",
    "RunNotFound",
    "RunReward",
    "SafetyFilter",
    "SafetyModel",
    "SessionNotFound",
    "SimulationDone",
    "Simulator",
    "SingleIntegrator",
    "StepResult",
    "StorageError",
    "Store",
    "StoredModel",
    "StoredRun",
    "Suggestion",
    "Uncertainty",
    "Unicycle",
    "Verification",
    "VerifyConfig",
    "WheelchairConfig",
    "World",
    "WorldMismatch",
    "WrongPin",
    "__version__",
    "clearance_reward",
    "credit_of",
    "default_db_path",
    "fit",
    "fit_config_for",
    "list_worlds",
    "load_dataset",
    "load_model",
    "make_dynamics",
    "margins",
    "paper_dataset",
    "ranking_rewards",
    "rating_rewards",
    "rewards_from_ratings",
    "scripted_dataset",
    "scripted_runs",
    "suggest",
    "uncertainty",
    "uncertainty_of",
    "verify",
]
