# yaml-language-server: $schema=../docs/scene.schema.json
# Thesis figure 7.5: the wall between two bubbles. Drawn as a wireframe, the flattened
# vertices of both spheres lie in one plane; render it shaded with --no-wireframe.
name: two bubbles and their wall
simulation:
  dt: 0.01
  steps: 150
  gravity: false
bubbles:
  - {position: [-0.035, 0.0, 0.0], radius: 0.05}
  - {position: [0.035, 0.0, 0.0], radius: 0.04}
camera:
  position: [0.1, 0.08, 0.2]
  target: [0.0, 0.0, 0.0]
  fov: 40
  orbit: 20
render: {width: 1280, height: 720, fps: 30, wireframe: true}
