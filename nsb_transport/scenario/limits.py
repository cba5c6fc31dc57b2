"""Limits on scenario files: what the loader refuses before anything runs (``scenarios/README.md``,
"Limits"). Each bounds a cost (time to read, memory, time per simulated second) or keeps a value
where the later stages (trim, hanging equilibrium, kernels) are known to work, so that a hostile
or mistaken file fails in the loader with one line naming its key instead of hanging, exhausting
memory or crashing in set-up.
"""

from __future__ import annotations

# --------------------------------------------------------------------------- the file

MAX_FILE_BYTES = 256 * 1024
"""Largest scenario file [bytes]. paper.yaml is 2.6 kB; MAX_WAYPOINTS waypoints are ~130 kB and
load in ~0.5 s (libyaml builds ~1 MB/s of Python objects here), so a bad file at the limit still
fails within about a second. 50 MB of waypoints parsed for over 150 s (killed) before."""
MAX_YAML_DEPTH = 32
"""Deepest nesting of YAML collections. A valid scenario nests at most 5 deep
(``formation.changes[i].offsets[j][k]``); libyaml's composer recurses in C and kills the process
(SIGSEGV) at ~1e5 levels, and its parser is quadratic in the depth."""
MAX_YAML_NODES = 100_000
"""Most YAML values (scalars and collections) with every alias expanded. Aliases are allowed (a
shared vector is handy) but a 400-byte alias bomb expands to 9^8 values: it took 10-13 s and gave
a 351 MB error line before. 100 000 is 4x the largest file (MAX_WAYPOINTS points are 4 values each)
and is checked in milliseconds."""
MAX_INTEGER_DIGITS = 20
"""Longest integer literal [digits] (int64 has 19). Python refuses to convert more than 4300
digits (a traceback before); longer literals are kept as ``OversizeInteger`` and rejected at
their key."""
MAX_NAME_CHARS = 100
"""Longest scenario ``name`` [characters]: it names the run directory of ``launch`` and the bag's
metadata, and must not hold a path separator."""
MAX_MESSAGE_CHARS = 400
"""Longest error line [characters]; values are quoted shortened (``reprlib``) well within it."""

# --------------------------------------------------------------------------- counts

MIN_VEHICLES = 2
"""Fewest vehicles: the null-space controller's formation and load-share tasks need two
(``NsbController`` refuses one, after the run directory existed, before)."""
MAX_VEHICLES = 16
"""Most vehicles. The testbed costs ~5 us per vehicle and physics step and task 1 has n (n - 1) / 2
rows: 16 run at about half the speed of 8 (the bench: 8 vehicles 10-22x real time); the sweeps
draw at most 8."""
MAX_CABLE_MASSES = 200
"""Most point masses per cable (Table I: 39). Four cables cost ~0.44 us per mass and physics step
(the bench: 4 x 80 masses 52 us per step, 4 x 39 35 us), so 200 make the paper's run ~3x slower;
the start's hanging equilibrium of 16 cables of 200 masses is solved in ~0.2 s (of 400: 1 s).
1e8 masses asked for 8.9 GiB before."""
MAX_CABLE_LENGTH_M = 100.0
"""Longest cable [m] (Table I: 6 m; the sweeps draw 3-10 m). The start's hanging equilibrium is
solved by Newton's method: 1000 m still converges, 5000 m of 400 masses failed after 10 s."""
MAX_WAYPOINTS = 5000
"""Most points of a ``waypoints`` path; the cubic spline and its arc-length table are built in
~0.1 s at the limit."""
MAX_OBSTACLES = 100
"""Most obstacles: every LiDAR beam and every clearance sample is tested against each (a scan
costs ~0.3 us per beam and obstacle)."""
MAX_GUSTS = 100
"""Most wind gusts (the wind is summed over them at every physics step)."""
MAX_CHANGES = 100
"""Most formation changes and most load-share changes (each formation blend is checked at
50 instants for the inter-vehicle distance, and the shares are evaluated through the list)."""
MAX_LIDAR_BEAMS = 20_000
"""Most LiDAR beams per scan and vehicle (horizontal_fov_deg / horizontal_resolution_deg x
vertical_channels; default 180 x 16 = 2880). A scan costs ~0.3 us per beam and obstacle and its
points go into the bag."""
MAX_FORCE_FILTER_WINDOW = 10_000
"""Longest force moving average of the controller [updates] (default 4; 10 000 is ~170 s at
60 Hz). The window is a buffer allocated at start."""
MAX_TRACKER_SAMPLES = 1_000_000
"""Most points the controller's closest-point tracker samples in one search: the first searches the
whole path, later ones 2 x tracker_window_m, every tracker_step_m (default 0.25 m: 2277 on the
paper's path). A million positions take ~0.15 s and 64 MB; tracker_step_m 1e-300 asked numpy for
an impossible array after validation before."""
MAX_CABLE_SUBSTEPS = 100
"""Most cable sub-steps per physics step, given (``testbed.cable_substeps``) or computed for
stability (``CableSystemParams.stable_substeps``: 3 for Table I at 1 ms). The stable count grows
with sqrt(spring_rate / link_mass): spring_rate 1e12 N/m needed ~28 000, a run ~10 000x slower."""

# --------------------------------------------------------------------------- magnitudes

MAX_DURATION_S = 6 * 3600.0
"""Longest run [s], given or from ``end_of_path`` (the paper's run is 284 s; at its ~20x real time
6 h of flight take ~18 min of wall time). ``duration: 1e300`` was accepted before. Times in the
file (changes, wind, gusts) are bounded by it too."""
MAX_EXTENT_M = 100_000.0
"""Largest coordinate or length [m] (positions, path sizes, obstacles, formation offsets and side,
the payload's edge). The world is local (flat ground, uniform gravity); 100 km keeps float64 positions
finer than 1e-11 m, and path and equilibrium solvers fail on values like 1e300."""
MAX_PATH_LENGTH_M = 10_000.0
"""Longest path [m] (the paper's figure-eight: 569 m). Curved paths keep a position and tangent
table every 5 cm (a 10 km figure-eight: 200 000 points, 10 MB, built in 0.15 s) and the tracker
samples the whole path once; a helix of 1e9 turns asked for 1.8 TiB before."""
MIN_PATH_LENGTH_M = 0.01
"""Shortest path [m] (the hover path's 1 cm line): the tracker divides by the length."""
MIN_PHYSICS_STEP_S = 1e-5
"""Shortest physics step [s] (the paper's 1 ms / 100): finer steps only cost time, 1e-9 s made a
2 s run last ~20 h."""
MIN_RATE_HZ = 1.0
"""Slowest adaptation and controller rate [Hz]: a period is the loop's time step, and the run
overshoots its end by up to a period (0.001 Hz ran a 2 s scenario for 3 s)."""
MAX_WIND_SPEED_M_S = 50.0
"""Largest wind speed, mean plus gusts [m/s] (the paper's 8.5 m/s; 50 m/s is a hurricane's). The
cable drag grows with its square and a 1e300 m/s wind overflowed the kernels."""

MAX_PARAMETER_MAGNITUDE = 1e9
"""Largest magnitude of a number in the parameter sections (``controller``, ``adaptation``,
``helicopter``, ``environment``, ``lidar``, ``testbed``, ``cable``, ``payload``, ``record``).
The largest default is 1e4 (``cable.spring_rate``); 1e300 overflowed the thrust check
(``main_rotor_radius_m``) before anything was checked."""
MIN_PARAMETER_MAGNITUDE = 1e-12
"""Smallest magnitude of a non-zero number in the parameter sections (the smallest default is
``helicopter.inflow_tolerance``, 1e-10); 1e-300 squared is 0, a division by zero in the model."""

# --------------------------------------------------------------------------- memory

MAX_RUN_MEMORY_BYTES = 2 * 1024**3
"""Largest memory a run may be estimated to need [bytes] (``run_memory_bytes``): 2 GiB, a tenth
of this 23 GB machine, so two sweep workers and the node graph still fit."""
BYTES_PER_CONTROLLER_UPDATE = 800
"""Memory per controller update kept by the run metrics for the whole run [bytes], plus
BYTES_PER_UPDATE_VEHICLE per vehicle: measured with tracemalloc 750 + 24 n (a time, the path
error and three per-vehicle arrays in Python lists), plus the arrays the summary makes of them."""
BYTES_PER_UPDATE_VEHICLE = 48
"""Per vehicle and controller update [bytes] (formation error, measured and desired shares)."""
BYTES_PER_PHYSICS_SAMPLE = 200
"""Memory per physics sample (``record.states_hz``) kept by the run metrics [bytes], plus
BYTES_PER_SAMPLE_VEHICLE per vehicle: measured 190 + 8 n (a time and the cable-force norms, kept
for the band-pass at the end, which makes filtered copies of them)."""
BYTES_PER_SAMPLE_VEHICLE = 40
"""Per vehicle and physics sample [bytes]."""
BYTES_PER_CABLE_MASS = 400
"""Testbed and recorder memory per cable point mass [bytes] (state, forces, kernel work arrays,
the recorder's cable chains of a block)."""
BYTES_PER_LIDAR_BEAM = 200
"""Memory per LiDAR beam of one vehicle's scan [bytes] (directions, hit points, the scan message
of a recorded block)."""
RUN_MEMORY_BASE_BYTES = 400 * 1024**2
"""What any run needs before the terms above [bytes]: the interpreter, numpy, scipy, numba, the
compiled kernels, the bag writer and the figures (a 60 s two-vehicle run with its bag peaked at
220 MB resident here; 400 MB leaves room for matplotlib and the writer's buffers)."""
