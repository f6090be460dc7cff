"""The synthetic rig: scene families, contrast modes, camera and contact simulation.

``GENERATOR_VERSION`` names what the generator produces: any change to a scene's height
map, image or contacts for the same settings and seed (the service planner's output
included) needs a new version; ``tests/training/test_sim_golden.py`` enforces it.
"""

GENERATOR_VERSION = "celldepth-sim 2"
