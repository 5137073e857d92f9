"""The runs *Load example runs* gives: scripted drivers in a world, shipped pre-simulated for the
bundled worlds.

Simulating the 12 runs (:func:`casl.simulation.drivers.scripted_dataset`, seed 0) takes 0.5-1.5 s
of Python on the server (cluttered's the most), half of the click-to-map time. For each bundled
world, with the default chair, they are shipped as ``casl/worlds/examples/NAME.json.gz``, together
with the digest of the world and the chair they were driven with; :func:`example_dataset` reads
them when both still match and simulates otherwise (another world, chair or count, or a bundled
world edited since). ``python -m casl.simulation.examples`` writes them again; a test holds them
to a fresh simulation, so a change of the drivers or the simulator cannot leave them stale.
"""

from __future__ import annotations

import gzip
import hashlib
import json
from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path

from casl.data.demonstrations import Dataset
from casl.data.world import World, list_worlds
from casl.simulation.drivers import scripted_dataset
from casl.simulation.sim import WheelchairConfig

EXAMPLE_RUNS = 12
EXAMPLES_DIR: Traversable = resources.files("casl") / "worlds" / "examples"
FORMAT = "casl.examples/v1"


def digest(world: World, config: WheelchairConfig) -> str:
    """What the shipped runs were driven in: the world and the chair, as SHA-256 of their JSON."""
    text = world.model_dump_json() + "\n" + config.model_dump_json()
    return hashlib.sha256(text.encode()).hexdigest()


def example_dataset(
    world: World, config: WheelchairConfig | None = None, *, n_runs: int = EXAMPLE_RUNS
) -> Dataset:
    """The ``n_runs`` scripted example runs in ``world`` with chair ``config`` (module docstring):
    the shipped ones when they are these, else simulated."""
    cfg = config or WheelchairConfig()
    if n_runs == EXAMPLE_RUNS:
        shipped = _shipped(world, cfg)
        if shipped is not None:
            return shipped
    return scripted_dataset(world, n_runs=n_runs, seed=0, config=cfg)


def _shipped(world: World, config: WheelchairConfig) -> Dataset | None:
    entry = EXAMPLES_DIR / f"{world.name}.json.gz"
    if not entry.is_file():
        return None
    data = json.loads(gzip.decompress(entry.read_bytes()))
    if data.get("format") != FORMAT or data.get("digest") != digest(world, config):
        return None
    return Dataset.model_validate(data["dataset"])


def write_examples(directory: Path) -> list[Path]:
    """Simulate every bundled world's example runs (default chair) into ``directory``."""
    directory.mkdir(parents=True, exist_ok=True)
    written = []
    for name in list_worlds():
        world, cfg = World.load(name), WheelchairConfig()
        dataset = scripted_dataset(world, n_runs=EXAMPLE_RUNS, seed=0, config=cfg)
        payload = {
            "format": FORMAT,
            "digest": digest(world, cfg),
            "dataset": dataset.model_dump(mode="json"),
        }
        path = directory / f"{name}.json.gz"
        path.write_bytes(gzip.compress(json.dumps(payload).encode(), mtime=0))
        written.append(path)
    return written


def main() -> None:
    """Write the shipped example runs again (after a change of the drivers or the simulator)."""
    target = Path(str(EXAMPLES_DIR))
    for path in write_examples(target):
        print(f"wrote {path} ({path.stat().st_size / 1e3:.0f} kB)")


if __name__ == "__main__":
    main()


__all__ = ["EXAMPLE_RUNS", "example_dataset", "write_examples"]
