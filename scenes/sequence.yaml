# yaml-language-server: $schema=../docs/scene.schema.json
# Bubbles arrive one by one, drifting in from all sides, and cluster.
name: a sequence of arriving bubbles
simulation:
  dt: 0.01
  steps: 600
  gravity: false
  # light viscous drag: bubbles coast in. Film (Laplacian) damping takes up the snap of
  # each arrival: at 0.3 an accurate solve threw a bubble out of the cluster; at 4 a spring
  # just fading in coupled a slow bubble to a fast one in full (the normalised Laplacian
  # counts springs, not their weights: README, Known gaps) and threw it out
  damping: {viscous: 0.0001, laplacian: 1.0}
bubbles:
  # pairs from opposite sides, so the cluster gathers in place (no net momentum)
  - {position: [0.0, 0.0, 0.0], radius: 0.05}
  - {position: [0.299, 0.030, 0.000], radius: 0.04, velocity: [-0.2488, -0.0249, -0.0000], spawn: 0.3}
  - {position: [-0.299, -0.030, -0.000], radius: 0.04, velocity: [0.2488, 0.0249, 0.0000], spawn: 0.3}
  - {position: [0.030, 0.298, 0.015], radius: 0.035, velocity: [-0.0248, -0.2485, -0.0124], spawn: 1.1}
  - {position: [-0.030, -0.298, -0.015], radius: 0.035, velocity: [0.0248, 0.2485, 0.0124], spawn: 1.1}
  - {position: [0.015, -0.030, 0.298], radius: 0.045, velocity: [-0.0124, 0.0248, -0.2485], spawn: 1.9}
  - {position: [-0.015, 0.030, -0.298], radius: 0.045, velocity: [0.0124, -0.0248, 0.2485], spawn: 1.9}
  - {position: [0.173, 0.173, 0.173], radius: 0.03, velocity: [-0.1443, -0.1443, -0.1443], spawn: 2.7}
  - {position: [-0.173, -0.173, -0.173], radius: 0.03, velocity: [0.1443, 0.1443, 0.1443], spawn: 2.7}
  - {position: [0.195, -0.195, -0.117], radius: 0.038, velocity: [-0.1627, 0.1627, 0.0976], spawn: 3.5, smoky: true}
  - {position: [-0.195, 0.195, 0.117], radius: 0.038, velocity: [0.1627, -0.1627, -0.0976], spawn: 3.5}
camera:
  position: [0.28, 0.14, 0.4]
  target: [0.0, 0.0, 0.0]
  fov: 45
  orbit: 6
render: {width: 1280, height: 720, fps: 30}
