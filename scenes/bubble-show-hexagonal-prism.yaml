# yaml-language-server: $schema=../docs/scene.schema.json
# Thesis figure 7.2: six bubbles in a ring, one above, one below, then the smoky centre,
# which its eight neighbours press into a hexagonal prism.
name: Bubble Show - hexagonal prism
simulation:
  dt: 0.01
  steps: 520
formations:
  - kind: hexagonal-prism
    radius: 0.05
    start: 0.2
    interval: 0.4
camera:
  position: [0.22, 0.16, 0.26]
  target: [0.0, 0.0, 0.0]
  fov: 40
  orbit: 10
render: {width: 1280, height: 720, fps: 30}
