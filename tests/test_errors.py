"""The bridge's exceptions: one module, standard bases, and a refusal that says what was refused."""

from __future__ import annotations

import inspect

import pytest

import sitl_bridge
from sitl_bridge import errors
from sitl_bridge.link.client import command, identify
from sitl_bridge.link.transport import mavlink, open_link


def test_every_exception_lives_in_errors_and_subclasses_a_standard_one() -> None:
    defined = {n for n, c in inspect.getmembers(errors, inspect.isclass)
               if c.__module__ == errors.__name__}
    assert defined == set(errors.__all__)
    for name in errors.__all__:
        cls = getattr(errors, name)
        assert issubclass(cls, errors.BridgeError) or cls is errors.BridgeError
        assert any(b.__module__ == "builtins" and b is not object for b in cls.__mro__[1:]), name
    for name in ("BridgeError", "LogError", "ParamFileError", "CampaignError"):
        assert getattr(sitl_bridge, name) is getattr(errors, name)


def test_a_refused_command_keeps_its_command_and_result() -> None:
    with sitl_bridge.SimVehicle() as sim:
        link = open_link(f"udpout:127.0.0.1:{sim.port}")
        try:
            info = identify(link, 10.0)
            # an interval for a message id the vehicle does not stream: MAV_RESULT_DENIED
            with pytest.raises(errors.VehicleRefused) as caught:
                command(link, info, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, [99999.0, 1e5])
        finally:
            link.close()
    exc = caught.value
    assert (exc.command, exc.result, exc.result_name) == (
        mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAV_RESULT_DENIED, "DENIED")
    assert exc.param is None
    assert isinstance(exc, RuntimeError)


def test_a_refused_parameter_names_it() -> None:
    exc = errors.VehicleRefused("MC_ROLL_P: vehicle kept 4, refused 40", param="MC_ROLL_P")
    assert (exc.param, exc.command, exc.result, exc.result_name) == ("MC_ROLL_P", None, None,
                                                                     None)
