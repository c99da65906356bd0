"""The adapter defaults (AdapterBase) and the optional-feature protocols, on every engine."""

import pytest

from bipedbench.engines.base import AdapterBase, BareLoop, ContactSwitches, FlatFeet
from bipedbench.engines.registry import get_engine
from tests.conftest import engine_params


class Flat(AdapterBase):
    """The least an adapter on the defaults defines for its feet: 8 floats."""

    def foot_state_flat(self) -> tuple[float, ...]:
        return (0.1, -0.9, 0.3, -0.95, 1.0, -2.0, 3.0, -4.0)


def test_foot_state_is_built_from_the_flat_floats():
    pos, vel = Flat().foot_state()
    assert pos.tolist() == [[0.1, -0.9], [0.3, -0.95]] and vel.tolist() == [[1.0, -2.0], [3.0, -4.0]]
    assert Flat.foot_state_lag == 0.0 and Flat.step_map_resolution == 0.0
    assert Flat.native_mapping == () and Flat().close() is None
    assert isinstance(Flat(), FlatFeet) and not isinstance(Flat(), BareLoop)
    assert not isinstance(Flat(), ContactSwitches)


@pytest.mark.parametrize("engine", engine_params())
def test_every_adapter_inherits_the_defaults_and_declares_its_features(engine):
    cls = get_engine(engine)
    assert issubclass(cls, AdapterBase), engine
    # every stepped built-in has both fast paths
    if engine in ("mujoco", "pybullet", "dart", "pymunk"):
        assert issubclass(cls, BareLoop) and issubclass(cls, FlatFeet)
    if engine == "reference":
        assert issubclass(cls, ContactSwitches) and not issubclass(cls, FlatFeet)
