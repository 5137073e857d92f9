"""The learned safety value function and its ``casl.model/v1`` file.

``h(p) = sum_i theta_i exp(-|p - c_i|^2 / (2 sigma^2)) + bias``, with ``h >= 0`` the safe set. ``p`` is
the barrier point of the dynamics (``input`` in the file): the position itself for the single
integrator, the look-ahead point ``(x + l cos th, y + l sin th)`` for the unicycle. Everything needed
to evaluate ``h`` is in the file; the fit's configuration, status, timings and metrics ride along.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike

from casl.dynamics import ControlAffine, Unicycle, make_dynamics
from casl.errors import InvalidModel
from casl.files import read_json, write_json
from casl.kernel import Array, rbf_features

MODEL_FORMAT = "casl.model/v1"
InputKind = Literal["position", "lookahead"]


@dataclass(frozen=True, eq=False)
class SafetyModel:
    """An RBF safety value function ``h`` on the barrier point ``p`` (see the module docstring)."""

    sigma: float
    centers: Array
    theta: Array
    bias: float
    dynamics: str = "single_integrator"
    dynamics_params: dict[str, Any] = field(default_factory=dict)
    info: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        centers = np.asarray(self.centers, dtype=float).reshape(-1, 2)
        theta = np.asarray(self.theta, dtype=float).reshape(-1)
        if centers.shape[0] != theta.shape[0]:
            raise InvalidModel(f"{centers.shape[0]} centers but {theta.shape[0]} theta values")
        if not (np.isfinite(self.sigma) and self.sigma > 0):
            raise InvalidModel(f"sigma must be a positive number, got {self.sigma}")
        if not (
            np.all(np.isfinite(centers)) and np.all(np.isfinite(theta)) and np.isfinite(self.bias)
        ):
            raise InvalidModel("centers, theta and bias must be finite numbers")
        centers.setflags(write=False)
        theta.setflags(write=False)
        object.__setattr__(self, "centers", centers)
        object.__setattr__(self, "theta", theta)
        object.__setattr__(self, "bias", float(self.bias))
        object.__setattr__(self, "sigma", float(self.sigma))

    @property
    def input(self) -> InputKind:
        """Which point ``h`` takes: ``position`` or ``lookahead``."""
        return "lookahead" if self.dynamics == Unicycle.name else "position"

    def dynamics_model(self) -> ControlAffine:
        return make_dynamics(self.dynamics, **self.dynamics_params)

    def h(self, points: ArrayLike) -> Array:
        """``h`` at barrier points ``(k, 2)``: ``(k,)``."""
        p = np.atleast_2d(np.asarray(points, dtype=float))
        return rbf_features(p, self.centers, self.sigma) @ self.theta + self.bias

    def grad(self, points: ArrayLike) -> Array:
        """``grad h`` at barrier points ``(k, 2)``: ``(k, 2)``."""
        p = np.atleast_2d(np.asarray(points, dtype=float))
        w = rbf_features(p, self.centers, self.sigma) * self.theta  # (k, c)
        return (w @ self.centers - w.sum(axis=1, keepdims=True) * p) / (self.sigma**2)

    def h_and_grad(self, point: ArrayLike) -> tuple[float, Array]:
        """``h`` and ``grad h`` at one barrier point ``(2,)``, sharing the kernel evaluation."""
        p = np.asarray(point, dtype=float).reshape(2)
        d = self.centers - p
        w = np.exp(np.einsum("ij,ij->i", d, d) / (-2.0 * self.sigma**2)) * self.theta
        return float(w.sum() + self.bias), (w @ d) / (self.sigma**2)

    def h_states(self, states: ArrayLike) -> Array:
        """``h`` of states ``(k, n)`` of the model's dynamics (through their barrier points)."""
        return self.h(self.dynamics_model().barrier_point(np.asarray(states, dtype=float)))

    def to_json_dict(self) -> dict[str, Any]:
        lookahead = self.dynamics_params.get("lookahead", Unicycle().lookahead)
        return {
            "format": MODEL_FORMAT,
            "kernel": "rbf",
            "formula": "h(p) = sum_i theta_i exp(-|p - c_i|^2 / (2 sigma^2)) + bias",
            "input": self.input,
            **({"lookahead": lookahead} if self.input == "lookahead" else {}),
            "dynamics": self.dynamics,
            "dynamics_params": self.dynamics_params,
            "sigma": self.sigma,
            "centers": self.centers.tolist(),
            "theta": self.theta.tolist(),
            "bias": self.bias,
            **self.info,
        }

    def save(self, path: str | Path) -> None:
        """Write the ``casl.model/v1`` JSON file (through a temporary file, so a crash never leaves
        half a model where a good one was)."""
        write_json(path, self.to_json_dict(), indent=1)

    @classmethod
    def from_json_dict(cls, data: Any) -> SafetyModel:
        """Validate a parsed ``casl.model/v1`` document."""
        if not isinstance(data, dict):
            raise InvalidModel("a casl model must be a JSON object")
        if data.get("format") != MODEL_FORMAT:
            raise InvalidModel(
                f"field 'format' must be {MODEL_FORMAT!r}, got {data.get('format')!r}"
            )
        if data.get("kernel") != "rbf":
            raise InvalidModel(f"field 'kernel' must be 'rbf', got {data.get('kernel')!r}")
        missing = [k for k in ("sigma", "centers", "theta", "bias") if k not in data]
        if missing:
            raise InvalidModel(f"missing field {missing[0]!r}")
        known = {
            "format",
            "kernel",
            "formula",
            "input",
            "lookahead",
            "dynamics",
            "dynamics_params",
            "sigma",
            "centers",
            "theta",
            "bias",
        }
        try:
            dynamics = str(data.get("dynamics", "single_integrator"))
            params = dict(data.get("dynamics_params") or {})
            if "lookahead" in data and dynamics == Unicycle.name:
                params.setdefault("lookahead", float(data["lookahead"]))
            make_dynamics(dynamics, **params)
            return cls(
                sigma=float(data["sigma"]),
                centers=np.array(data["centers"], dtype=float),
                theta=np.array(data["theta"], dtype=float),
                bias=float(data["bias"]),
                dynamics=dynamics,
                dynamics_params=params,
                info={k: v for k, v in data.items() if k not in known},
            )
        except InvalidModel:
            raise
        except (TypeError, ValueError) as exc:
            raise InvalidModel(f"malformed model: {exc}") from exc


def load_model(path: str | Path) -> SafetyModel:
    """Read and validate a ``casl.model/v1`` JSON file."""
    return SafetyModel.from_json_dict(read_json(path, kind="model", error=InvalidModel))
