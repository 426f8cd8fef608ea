import numpy as np
import pytest
import torch

from flona.config import compose, to_dataclass
from flona.data.generation import generate_world
from flona.scenes import FurnitureConfig, LayoutConfig

# A world small enough to build in a few seconds: one small and one medium scene, few episodes.
MICRO_WORLD = ["world=tiny", "world.scenes={small: 1, medium: 1, large: 0}",
               "world.episodes_per_scene={small: 2, medium: 3, large: 3}", "world.camera.resolution=32"]


def world_cfg(overrides=()):
    return compose("generate", [*MICRO_WORLD, *overrides]).world


@pytest.fixture(scope="session")
def base_world():
    return compose("generate", ["world=small"]).world


@pytest.fixture(scope="session")
def layout_cfg(base_world):
    return to_dataclass(LayoutConfig, base_world.layout, "world.layout")


@pytest.fixture(scope="session")
def furniture_cfg(base_world):
    return to_dataclass(FurnitureConfig, base_world.furniture, "world.furniture")


@pytest.fixture(scope="session")
def micro_world(tmp_path_factory):
    """Root of a generated micro world (built once per test session)."""
    root = tmp_path_factory.mktemp("micro_world")
    generate_world(root, world_cfg(), seed=0, workers=1, show_progress=False)
    return root


@pytest.fixture(scope="session", autouse=True)
def _private_cache_dir(tmp_path_factory):
    """Pre-flight checks remember what passed in a folder of the test session, not the user's cache dir."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("FLONA_CACHE_DIR", str(tmp_path_factory.mktemp("flona_cache")))
        yield


@pytest.fixture
def rng():
    return np.random.default_rng(0)


@pytest.fixture(autouse=True)
def _seed_and_one_thread():
    """Seeded, and one intra-op thread: tiny test models gain nothing from two, and lose a lot on a busy CPU."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    yield
    torch.set_num_threads(threads)
