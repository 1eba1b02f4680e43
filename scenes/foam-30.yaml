# yaml-language-server: $schema=../docs/scene.schema.json
# Thesis figure 7.3: a foam of 30 bubbles settling into one cluster.
name: foam of 30 bubbles
simulation:
  dt: 0.01
  steps: 240
  gravity: false
  damping: {viscous: 0.05, laplacian: 0.05}
foam:
  - count: 30
    radius: [0.03, 0.055]
    seed: 7
camera:
  position: [0.3, 0.18, 0.42]
  target: [0.0, 0.0, 0.0]
  fov: 40
  orbit: 15
render: {width: 1280, height: 720, fps: 30}
