"""Real flight stacks in the loop: PX4 (SIH) and ArduPilot (``--model JSON`` served by our
physics) SITL binaries, started in a fresh temporary cwd and always stopped.

* :mod:`.launch` finds the binaries (``MAVQUAD_SITL_DIR``, ``--sitl PATH``, default
  ``<repo>/../shared/sitl``) and runs processes in their own process group, stopped at exit,
  on SIGINT/SIGTERM and on failure.
* :mod:`.px4` and :mod:`.ardupilot` start each stack and give it the design's airframe.
* :mod:`.authority` states the torque one unit of each stack's normalised rate-controller
  output is, from the airframe, for both the export and the stacks' physics.
* :mod:`.jsonsim` is the ArduPilot JSON physics server built on :mod:`sitl_bridge.sim.physics`.
"""
