# Reference scene for tests/test_render.py::test_single_bubble_matches_reference.
# Regenerate the reference image with `make references` after an intended change of look.
name: reference - one bubble, default cube map
simulation: {steps: 0, gravity: false}
bubbles:
  - {position: [0.0, 0.0, 0.0], radius: 0.05}
camera: {position: [0.0, 0.02, 0.2], target: [0.0, 0.0, 0.0], fov: 40}
render: {width: 160, height: 120, fps: 1, environment: default}
