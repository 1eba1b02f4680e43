# yaml-language-server: $schema=../docs/scene.schema.json
# Thesis figure 7.1: six bubbles enter one by one around a centre, then a smoke-filled
# bubble enters in the middle and its six neighbours press it into a cube. A wire frame
# (formation.frame) holds the six in their slots, as a Bubble Show performer does.
name: Bubble Show - cube
simulation:
  dt: 0.01
  steps: 450
formations:
  - kind: cube
    center: [0.0, 0.0, 0.0]
    radius: 0.05
    start: 0.2
    interval: 0.4
camera:
  position: [0.2, 0.09, 0.27]
  target: [0.0, 0.0, 0.0]
  fov: 38
  orbit: 12
render:
  width: 1280
  height: 720
  fps: 30
