# Imports a .glb written by salad (`salad generate --out x.glb`, `toGlb`) with
# Blender's own glTF importer and prints what an animator would see: the
# armature's bones, the action's frame range and the bones' world positions
# against the joints of the motion's JSON export.
#   blender -b --factory-startup --python scripts/eval/blender-import.py -- motion.glb motion.json
import json
import sys

import bpy
import numpy

# Debian's Blender 3.4 importer still says np.bool, which its numpy 1.24 removed.
if "bool" not in numpy.__dict__:
    numpy.bool = bool

glb, ref = sys.argv[sys.argv.index("--") + 1 :][:2]
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.import_scene.gltf(filepath=glb)
arm = next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")
meshes = [o for o in bpy.context.scene.objects if o.type == "MESH"]
action = arm.animation_data.action
motion = json.load(open(ref))
names = [b.name for b in arm.data.bones]
print(f"armature {arm.name}: {len(names)} bones; meshes {[m.name for m in meshes]}")
print(f"action {action.name}: frames {action.frame_range[0]:.0f}-{action.frame_range[1]:.0f}, scene fps {bpy.context.scene.render.fps}")
scene = bpy.context.scene
fps = motion["fps"]
order = ["pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2", "left_ankle",
         "right_ankle", "spine3", "left_foot", "right_foot", "neck", "left_collar", "right_collar", "head",
         "left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist"]
worst, first = 0.0, 0.0
start = action.frame_range[0]
for f in range(0, motion["frames"], max(1, motion["frames"] // 8)):
    # The importer keys the motion's time t at scene frame start + t * scene fps.
    x = start + f * scene.render.fps / fps
    scene.frame_set(int(x), subframe=x - int(x))
    for j, name in enumerate(order):
        pb = arm.pose.bones.get(name)
        head = arm.matrix_world @ pb.head
        # Blender is Z up: glTF (x, y, z) imports as (x, -z, y).
        jx, jy, jz = motion["joints"][f][j]
        d = ((head.x - jx) ** 2 + (head.y + jz) ** 2 + (head.z - jy) ** 2) ** 0.5
        worst = max(worst, d)
        first = max(first, d) if f == 0 else first
print(f"bone heads vs the motion's joints: first frame {first * 1000:.2f} mm, 9 frames max {worst * 1000:.1f} mm")
