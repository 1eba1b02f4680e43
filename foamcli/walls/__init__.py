"""The walls of a foam, shared by the simulation and the drawing (pure numpy/scipy).

- ``planes``: the radical plane of two spheres, the wall's disk (thesis 4.8-4.10);
- ``disk``: a wall's disk cut by half-planes: is anything left, and how much;
- ``faces``: which walls are visible and how much of each is a face (model.md §7), in
  numpy batches;
- ``kernels``: the same, one compiled pass per pair (numba), as the finder runs it;
- ``cells``: each bubble's cell, its volume, free area and their derivatives;
- ``frame``: a frame's walls packed as the shaders read them.
"""
