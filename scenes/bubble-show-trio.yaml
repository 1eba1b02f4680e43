# yaml-language-server: $schema=../docs/scene.schema.json
# Three formations in one scene: a tetrahedron, a cube and a dodecahedron side by side,
# built one after the other.
name: Bubble Show - three formations
simulation:
  dt: 0.01
  steps: 600
formations:
  - {kind: tetrahedron, center: [-0.26, 0.0, 0.0], radius: 0.045, start: 0.1, interval: 0.15}
  - {kind: cube, center: [0.0, 0.0, 0.0], radius: 0.045, start: 1.0, interval: 0.15}
  - {kind: dodecahedron, center: [0.28, 0.0, 0.0], radius: 0.04, center_radius: 0.05,
     start: 2.2, interval: 0.12}
camera:
  position: [0.04, 0.16, 0.48]
  target: [0.01, 0.0, 0.0]
  fov: 42
render: {width: 1280, height: 720, fps: 30}
