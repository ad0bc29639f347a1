"""Your own controller of a 3-D scene for the tests (``--controller
tests/spatial_delegate.py:Delegate``): through the protocol, it steps the core's controller."""

import json

from dualarm.spatial import scene3d


class Delegate:
    """Your own controller through the protocol (``step(t, x, v, F)``, ``x = [q, p, quat]``,
    ``v = [q_dot, v, omega]``, ``F`` the hands' wrenches): it unpacks them and steps the core's
    controller of the scenario, so its runs must be the built-in ones to the bit."""

    sign = 1.0

    def __init__(self, setup):
        from dualarm import _core

        plant = scene3d.rust_plant(setup.scene, arms=setup.arms)
        self.ctl = _core.Controller.spatial(plant, json.dumps(setup.scenario), "delegate")

    def step(self, t, x, v, F):  # noqa: N803
        return self.ctl.step(t, x, v, self.sign * F)[0]


class Flipped(Delegate):
    """The same with the sensed wrench's sign flipped."""

    sign = -1.0


class Raises(Delegate):
    """The same, raising after 50 ms."""

    def step(self, t, x, v, F):  # noqa: N803
        if t > 0.05:
            raise RuntimeError("my bug")
        return super().step(t, x, v, F)
