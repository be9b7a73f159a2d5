import pytest

from fakes.world import WorldCamera, default_world
from rig.storage import write_model_atomic


@pytest.fixture
def small_rig_config(tmp_path):
    """A config whose fake world has a 640x512 camera: the whole pipeline, quickly."""
    world = default_world(5)
    world.camera = WorldCamera(width_px=640, height_px=512, fu=640.0, fv=640.0, skew=0.2, u0=319.5, v0=255.5)
    world.mount = world.mount.model_copy(update={"offset_mm": (150.0, 150.0, 150.0)})
    write_model_atomic(tmp_path / "world.json", world)
    config = tmp_path / "rig.toml"
    config.write_text(f'[fake]\nworld = "{tmp_path / "world.json"}"\n\n[plan]\ngroups = 6\n')
    return config


@pytest.fixture(scope="session")
def noise_free_session(tmp_path_factory):
    """(config, plan, complete session) of the noise-free world, shared by the crash-safety
    and the parser fuzzing tests (a fixture, as acquiring it takes seconds)."""
    from tests.rig.crash_sessions import plan_and_reference

    return plan_and_reference(tmp_path_factory.mktemp("noise-free"))
