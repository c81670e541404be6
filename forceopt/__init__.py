"""forceopt: infer where a hand touches a known rigid object and what forces it applies, from video.

Conventions (every module keeps them; see DESIGN.md §3):
- SI units everywhere (m, kg, s, N, N·m).
- The world frame is the static camera frame, OpenCV axes (x right, y down, z forward).
- Quaternions are unit and ordered (x, y, z, w), as PyBullet, SciPy and roma use.
- A rigid-body state is 13 numbers ``[p(3), q(4), v(3), ω(3)]`` in the world frame; p is the
  position of the centre of mass, ω the world-frame angular velocity.
- Contact points: (K, 3) in the object frame (origin at the COM); forces: (K, 3) world frame, N.
"""

__version__ = "0.1.0"
