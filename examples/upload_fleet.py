"""Upload one design to three vehicles; when one refuses, put every vehicle back.

a and b are the vehicles named after the design (a real PX4, say `udpin:127.0.0.1:14550`),
else simulated ones; c is always a simulated vehicle that refuses out-of-range values.
"""

import contextlib
import sys
import tempfile
from pathlib import Path

import sitl_bridge

design = sitl_bridge.load_design(sys.argv[1] if len(sys.argv) > 1 else "design.json")
params = sitl_bridge.export_params(design, "px4").params
params.values["MC_YAW_WEIGHT"] = 1.5  # outside PX4's documented [0, 1]: PX4 itself takes it

with tempfile.TemporaryDirectory() as tmp, contextlib.ExitStack() as running:
    urls = sys.argv[2:4]
    urls += [running.enter_context(sitl_bridge.SimVehicle()).url for _ in range(2 - len(urls))]
    c = running.enter_context(sitl_bridge.SimVehicle(strict_params=True))
    vehicles = {"a": urls[0], "b": urls[1], "c": c.url}
    reports = {}
    for name, url in vehicles.items():
        reports[name] = sitl_bridge.upload_params(
            url, params, design=design, allow_out_of_range=True,
            rollback_path=Path(tmp) / f"{name}.rollback.params")
        print(f"{name}: {reports[name].message}")
        if not reports[name].ok:  # roll back the vehicles that took it
            for other, report in reports.items():
                if report.ok:
                    sitl_bridge.rollback_params(vehicles[other], report)
                    print(f"{other}: rolled back")
            break
    for name, url in vehicles.items():
        now = sitl_bridge.download_params(url).values
        print(f"{name}: MC_YAW_WEIGHT = {now['MC_YAW_WEIGHT']:g}, "
              f"MC_ROLLRATE_P = {now['MC_ROLLRATE_P']:.4g}")
