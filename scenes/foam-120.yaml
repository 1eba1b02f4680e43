# yaml-language-server: $schema=../docs/scene.schema.json
# Thesis figure 7.4: a foam of 120 bubbles; a few smoky ones show the cells inside.
name: foam of 120 bubbles
simulation:
  dt: 0.01
  steps: 240
  gravity: false
  damping: {viscous: 0.05, laplacian: 0.05}
foam:
  - count: 120
    radius: [0.025, 0.05]
    seed: 3
camera:
  position: [0.3, 0.16, 0.42]
  target: [0.0, 0.0, 0.0]
  fov: 40
  orbit: 15
render: {width: 1280, height: 720, fps: 30}
