"""``sitl_bridge.stacks.autopilot.read_back`` (#27): never fly what was not read back. Against
our simulated vehicle over real UDP: values as set pass; a value changed behind the upload's
back (as a stack that reloaded its defaults after a restart has it) and a name the vehicle
lacks are refused, each named."""

from __future__ import annotations

import pytest
from sitl_procs import free_udp_port, running_sim

from sitl_bridge.link.client import identify
from sitl_bridge.link.transport import open_link
from sitl_bridge.params.upload import read_param, set_param
from sitl_bridge.stacks.autopilot import read_back
from sitl_bridge.stacks.launch import StackError


def test_read_back_passes_what_was_set_and_names_what_was_not() -> None:
    port = free_udp_port()
    with running_sim(port):
        link = open_link(f"udpout:127.0.0.1:{port}")
        try:
            info = identify(link, 5.0)
            _, ptype = read_param(link, info, "MC_ROLL_P")
            set_param(link, info, "MC_ROLL_P", 6.25, ptype)
            set_param(link, info, "MC_PITCH_P", 5.5, ptype)
            said: list[str] = []
            read_back(link, info, {"MC_ROLL_P": 6.25, "MC_PITCH_P": 5.5}, said.append)
            assert said == ["read back all 2 uploaded parameters: as uploaded"]
            set_param(link, info, "MC_ROLL_P", 4.0, ptype)  # the default, behind its back
            with pytest.raises(StackError, match=r"^refusing to fly what was not read back: "
                               r"the vehicle has MC_ROLL_P = 4 \(uploaded 6\.25\)$"):
                read_back(link, info, {"MC_ROLL_P": 6.25, "MC_PITCH_P": 5.5})
            with pytest.raises(StackError, match=r"NO_SUCH_PARAM unreadable"):
                read_back(link, info, {"MC_PITCH_P": 5.5, "NO_SUCH_PARAM": 1.0})
        finally:
            link.close()
