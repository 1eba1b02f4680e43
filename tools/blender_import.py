"""Import a foamsim .glb into Blender, headless, and say what came in (one JSON line
after "FOAMSIM "); optionally render a still of one frame through the show's camera.

    blender -b --factory-startup --python tools/blender_import.py -- show.glb [still.png FRAME]

The tests run it (tests/test_export.py); the README's picture of the cube show in
Blender is its still (Workbench, X-ray, so that the bubbles read as films).
"""
import json
import sys

import numpy

import bpy

# Debian's Blender 3.4 ships a glTF importer that still uses numpy.bool, which numpy 1.24
# removed; the alias is the builtin it always meant
if not hasattr(numpy, "bool"):
    numpy.bool = bool

args = sys.argv[sys.argv.index("--") + 1:]
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.import_scene.gltf(filepath=args[0])
scene = bpy.context.scene
objects = bpy.data.objects
ranges = [a.frame_range[:] for a in bpy.data.actions]
report = {"objects": len(objects),
          "meshes": sum(o.type == "MESH" for o in objects),
          "cameras": sum(o.type == "CAMERA" for o in objects),
          "actions": len(bpy.data.actions),
          "frame_start": min(r[0] for r in ranges) if ranges else None,
          "frame_end": max(r[1] for r in ranges) if ranges else None,
          "fps": scene.render.fps / scene.render.fps_base}
if len(args) >= 3:
    scene.camera = next(o for o in objects if o.type == "CAMERA")
    scene.frame_set(int(args[2]))
    scene.render.engine = "BLENDER_WORKBENCH"
    scene.render.resolution_x, scene.render.resolution_y = 640, 360
    shading = scene.display.shading
    shading.light, shading.color_type = "STUDIO", "MATERIAL"
    shading.show_xray, shading.xray_alpha = True, 0.35
    shading.show_specular_highlight = True
    scene.render.filepath = args[1]
    bpy.ops.render.render(write_still=True)
    report["still"] = args[1]
print("FOAMSIM " + json.dumps(report))
