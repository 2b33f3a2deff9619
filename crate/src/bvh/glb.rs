//! glTF 2.0 export (`.glb`): the skeleton as a skin, the motion as one
//! animation, and a stick-figure mesh bound to it, so that Blender, Unity,
//! Unreal and three.js import a moving character, not only a node tree.
//!
//! The joint rotations are the BVH exporter's (`write::solve`): the rest pose
//! is upright, faces +Z and holds the first frame's bone lengths; glTF's
//! axes (metres, +Y up, +Z forward) are HumanML3D's, so nothing is converted.
//! Node `j` is joint `j`; the mesh node comes after the joints.

use super::write::{solve, ExportError};
use crate::motion::quat::*;
use crate::skeleton::Skeleton;
use gltf::json;
use json::validation::{Checked::Valid, USize64};
use std::borrow::Cow;

/// Frames × joints positions (metres, Y up) as a binary glTF file at `fps`.
pub fn write_glb(skel: &Skeleton, frames: &[Vec<Vec3>], fps: f64) -> Result<Vec<u8>, ExportError> {
    let s = solve(skel, frames, fps)?;
    let n = skel.num_joints();
    let mut b = Builder::default();

    // The bind pose: rest offsets under the first frame's root position.
    let mut bind = vec![[0.0; 3]; n];
    for j in s.tree.parent_first() {
        bind[j] = match s.tree.parents[j] {
            None => s.root[0],
            Some(p) => add(bind[p], s.rest[j]),
        };
    }
    for j in 0..n {
        let children: Vec<_> = s.tree.children[j].iter().map(|&c| json::Index::new(c as u32)).collect();
        b.root.push(json::Node {
            name: Some(skel.joint_names[j].to_string()),
            translation: Some(f32x3(if s.tree.parents[j].is_none() { s.root[0] } else { s.rest[j] })),
            children: (!children.is_empty()).then_some(children),
            ..Default::default()
        });
    }
    let joints: Vec<json::Index<json::Node>> = (0..n).map(|j| json::Index::new(j as u32)).collect();

    // Inverse bind matrices: the rest pose has no rotation, so each is a translation.
    let ibm: Vec<f32> = bind
        .iter()
        .flat_map(|p| {
            let t = f32x3(scale(*p, -1.0));
            [1., 0., 0., 0., 0., 1., 0., 0., 0., 0., 1., 0., t[0], t[1], t[2], 1.]
        })
        .collect();
    let ibm = b.float_accessor(floats(&ibm), n, json::accessor::Type::Mat4, None, None);
    let skin = b.root.push(json::Skin {
        extensions: None,
        extras: Default::default(),
        inverse_bind_matrices: Some(ibm),
        joints,
        name: Some(skel.name.to_string()),
        skeleton: Some(json::Index::new(0)),
    });

    let mesh = stick_figure(&mut b, &s.tree.parents, &bind);
    let mesh_node =
        b.root.push(json::Node { name: Some("body".into()), mesh: Some(mesh), skin: Some(skin), ..Default::default() });
    b.root.push(json::Scene {
        extensions: None,
        extras: Default::default(),
        name: Some("motion".into()),
        nodes: vec![json::Index::new(0), mesh_node],
    });
    b.root.scene = Some(json::Index::new(0));

    animation(&mut b, &s.root, &s.local, fps);
    b.root.asset.generator = Some(format!("salad-web {}", env!("CARGO_PKG_VERSION")));
    Ok(b.finish())
}

/// One octahedral bone per parent-child pair (Blender's bone shape), bound
/// wholly to the parent joint, whose rotation turns it.
fn stick_figure(b: &mut Builder, parents: &[Option<usize>], bind: &[Vec3]) -> json::Index<json::Mesh> {
    let (mut pos, mut joint, mut index) = (Vec::<f32>::new(), Vec::<u8>::new(), Vec::<u16>::new());
    for (j, p) in parents.iter().enumerate() {
        let Some(p) = *p else { continue };
        let (head, tail) = (bind[p], bind[j]);
        let d = sub(tail, head);
        let len = norm(d);
        if len < 1e-6 {
            continue;
        }
        let axis = scale(d, 1.0 / len);
        let side = normalize(cross(axis, if axis[1].abs() < 0.9 { [0.0, 1.0, 0.0] } else { [1.0, 0.0, 0.0] }));
        let up = cross(axis, side);
        let (r, ring) = ((0.12 * len).min(0.035), add(head, scale(d, 0.2)));
        let base = (pos.len() / 3) as u16;
        let mut verts = vec![head, tail];
        for k in 0..4 {
            let a = k as f64 * std::f64::consts::FRAC_PI_2;
            verts.push(add(ring, add(scale(side, r * a.cos()), scale(up, r * a.sin()))));
        }
        for v in verts {
            pos.extend(f32x3(v));
            joint.extend([p as u8, 0, 0, 0]);
        }
        for k in 0..4u16 {
            let (a, c) = (base + 2 + k, base + 2 + (k + 1) % 4);
            index.extend([base, c, a, base + 1, a, c]);
        }
    }
    let count = pos.len() / 3;
    let (lo, hi) = bounds(&pos);
    let weights: Vec<f32> = (0..count).flat_map(|_| [1.0, 0.0, 0.0, 0.0]).collect();
    let target = Some(json::buffer::Target::ArrayBuffer);
    let positions = b.float_accessor(floats(&pos), count, json::accessor::Type::Vec3, Some((lo, hi)), target);
    let joints = b.typed_accessor(&joint, count, json::accessor::Type::Vec4, json::accessor::ComponentType::U8, target);
    let weights = b.float_accessor(floats(&weights), count, json::accessor::Type::Vec4, None, target);
    let bytes: Vec<u8> = index.iter().flat_map(|i| i.to_le_bytes()).collect();
    let indices = b.typed_accessor(
        &bytes,
        index.len(),
        json::accessor::Type::Scalar,
        json::accessor::ComponentType::U16,
        Some(json::buffer::Target::ElementArrayBuffer),
    );
    let attributes = [
        (json::mesh::Semantic::Positions, positions),
        (json::mesh::Semantic::Joints(0), joints),
        (json::mesh::Semantic::Weights(0), weights),
    ]
    .into_iter()
    .map(|(k, v)| (Valid(k), v))
    .collect();
    b.root.push(json::Mesh {
        extensions: None,
        extras: Default::default(),
        name: Some("stick figure".into()),
        primitives: vec![json::mesh::Primitive {
            attributes,
            extensions: None,
            extras: Default::default(),
            indices: Some(indices),
            material: None,
            mode: Valid(json::mesh::Mode::Triangles),
            targets: None,
        }],
        weights: None,
    })
}

/// The root's translation and every joint's rotation at each frame, linear.
fn animation(b: &mut Builder, root: &[Vec3], local: &[Vec<Quat>], fps: f64) {
    let times: Vec<f32> = (0..root.len()).map(|f| (f as f64 / fps) as f32).collect();
    let (t0, t1) = (times[0], times[times.len() - 1]);
    let input =
        b.float_accessor(floats(&times), times.len(), json::accessor::Type::Scalar, Some((vec![t0], vec![t1])), None);
    let mut samplers = Vec::new();
    let mut channels = Vec::new();
    let mut channel = |output, node: usize, path| {
        let sampler = json::Index::new(samplers.len() as u32);
        samplers.push(json::animation::Sampler {
            extensions: None,
            extras: Default::default(),
            input,
            interpolation: Valid(json::animation::Interpolation::Linear),
            output,
        });
        channels.push(json::animation::Channel {
            sampler,
            target: json::animation::Target {
                extensions: None,
                extras: Default::default(),
                node: json::Index::new(node as u32),
                path: Valid(path),
            },
            extensions: None,
            extras: Default::default(),
        });
    };
    let translations: Vec<f32> = root.iter().flat_map(|p| f32x3(*p)).collect();
    let out = b.float_accessor(floats(&translations), root.len(), json::accessor::Type::Vec3, None, None);
    channel(out, 0, json::animation::Property::Translation);
    for j in 0..local[0].len() {
        // glTF stores x, y, z, w; consecutive keys in one hemisphere so linear
        // interpolation takes the short way.
        let mut prev = IDENTITY;
        let mut q = Vec::with_capacity(4 * local.len());
        for frame in local {
            let mut r = qnormalize(frame[j]);
            if qdot(r, prev) < 0.0 {
                r = [-r[0], -r[1], -r[2], -r[3]];
            }
            prev = r;
            q.extend([r[1] as f32, r[2] as f32, r[3] as f32, r[0] as f32]);
        }
        let out = b.float_accessor(floats(&q), local.len(), json::accessor::Type::Vec4, None, None);
        channel(out, j, json::animation::Property::Rotation);
    }
    b.root.animations.push(json::Animation {
        extensions: None,
        extras: Default::default(),
        channels,
        name: Some("motion".into()),
        samplers,
    });
}

fn f32x3(v: Vec3) -> [f32; 3] {
    [v[0] as f32, v[1] as f32, v[2] as f32]
}

fn floats(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

fn bounds(xyz: &[f32]) -> (Vec<f32>, Vec<f32>) {
    let (mut lo, mut hi) = (vec![f32::MAX; 3], vec![f32::MIN; 3]);
    for p in xyz.chunks(3) {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    (lo, hi)
}

/// The JSON document and its one binary buffer, filled view by view.
#[derive(Default)]
struct Builder {
    root: json::Root,
    bin: Vec<u8>,
}

impl Builder {
    fn view(&mut self, bytes: &[u8], target: Option<json::buffer::Target>) -> json::Index<json::buffer::View> {
        let offset = self.bin.len();
        self.bin.extend_from_slice(bytes);
        // Every accessor's offset must be a multiple of its component size.
        self.bin.resize(self.bin.len().div_ceil(4) * 4, 0);
        self.root.push(json::buffer::View {
            buffer: json::Index::new(0),
            byte_length: USize64::from(bytes.len()),
            byte_offset: Some(USize64::from(offset)),
            byte_stride: None,
            name: None,
            target: target.map(Valid),
            extensions: None,
            extras: Default::default(),
        })
    }

    fn typed_accessor(
        &mut self,
        bytes: &[u8],
        count: usize,
        type_: json::accessor::Type,
        component: json::accessor::ComponentType,
        target: Option<json::buffer::Target>,
    ) -> json::Index<json::Accessor> {
        let view = self.view(bytes, target);
        self.root.push(json::Accessor {
            buffer_view: Some(view),
            byte_offset: None,
            count: USize64::from(count),
            component_type: Valid(json::accessor::GenericComponentType(component)),
            extensions: None,
            extras: Default::default(),
            type_: Valid(type_),
            min: None,
            max: None,
            name: None,
            normalized: false,
            sparse: None,
        })
    }

    fn float_accessor(
        &mut self,
        bytes: Vec<u8>,
        count: usize,
        type_: json::accessor::Type,
        bounds: Option<(Vec<f32>, Vec<f32>)>,
        target: Option<json::buffer::Target>,
    ) -> json::Index<json::Accessor> {
        let a = self.typed_accessor(&bytes, count, type_, json::accessor::ComponentType::F32, target);
        if let Some((lo, hi)) = bounds {
            let acc = &mut self.root.accessors[a.value()];
            acc.min = Some(lo.into());
            acc.max = Some(hi.into());
        }
        a
    }

    fn finish(mut self) -> Vec<u8> {
        self.root.buffers.push(json::Buffer {
            byte_length: USize64::from(self.bin.len()),
            name: None,
            uri: None,
            extensions: None,
            extras: Default::default(),
        });
        let text = json::serialize::to_vec(&self.root).expect("glTF JSON serialises");
        let glb = gltf::binary::Glb {
            header: gltf::binary::Header { magic: *b"glTF", version: 2, length: 0 },
            json: Cow::Owned(text),
            bin: Some(Cow::Owned(self.bin)),
        };
        glb.to_vec().expect("writing to memory cannot fail")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::skeleton::HUMANML3D;

    fn motion() -> Vec<Vec<Vec3>> {
        crate::bvh::write::tests::canonical_motion(12, 0.3)
    }

    fn to_f64(v: [f32; 3]) -> Vec3 {
        [v[0] as f64, v[1] as f64, v[2] as f64]
    }

    /// Joint positions at every key, read back with the `gltf` crate: each
    /// node's static translation, the animated channels over it, composed
    /// down the node tree.
    fn read_back(bytes: &[u8]) -> (Vec<Vec<Vec3>>, gltf::Document) {
        let g = gltf::Gltf::from_slice(bytes).expect("a valid glTF file");
        let blob = g.blob.clone().expect("a binary chunk");
        let nodes: Vec<_> = g.nodes().collect();
        let mut trans: Vec<Vec<Vec3>> = nodes.iter().map(|n| vec![to_f64(n.transform().decomposed().0)]).collect();
        let mut rot: Vec<Vec<Quat>> = nodes.iter().map(|_| vec![IDENTITY]).collect();
        let anim = g.animations().next().expect("one animation");
        let mut keys = 0;
        for ch in anim.channels() {
            let r = ch.reader(|_| Some(&blob));
            keys = r.read_inputs().unwrap().count();
            let node = ch.target().node().index();
            match r.read_outputs().unwrap() {
                gltf::animation::util::ReadOutputs::Translations(t) => trans[node] = t.map(to_f64).collect(),
                gltf::animation::util::ReadOutputs::Rotations(q) => {
                    rot[node] = q.into_f32().map(|[x, y, z, w]| [w as f64, x as f64, y as f64, z as f64]).collect()
                }
                _ => panic!("unexpected channel"),
            }
        }
        let mut parent = vec![None; nodes.len()];
        for n in &nodes {
            for c in n.children() {
                parent[c.index()] = Some(n.index());
            }
        }
        // A node without a channel keeps its static value at every key.
        fn at<T: Copy>(v: &[T], f: usize) -> T {
            v[if v.len() == 1 { 0 } else { f }]
        }
        let frames = (0..keys)
            .map(|f| {
                let (mut pos, mut glob) = (vec![[0.0; 3]; 22], vec![IDENTITY; 22]);
                for j in 0..22 {
                    let (t, q) = (at(&trans[j], f), at(&rot[j], f));
                    (pos[j], glob[j]) = match parent[j] {
                        None => (t, q),
                        Some(p) => (add(pos[p], qrot(glob[p], t)), qmul(glob[p], q)),
                    };
                }
                pos
            })
            .collect();
        (frames, g.document)
    }

    #[test]
    fn joints_read_back_from_the_animation() {
        let frames = motion();
        let bytes = write_glb(&HUMANML3D, &frames, 20.0).unwrap();
        let (back, doc) = read_back(&bytes);
        assert_eq!(back.len(), frames.len());
        let mut max = 0f64;
        for (a, b) in frames.iter().zip(&back) {
            for j in 0..22 {
                max = max.max(norm(sub(a[j], b[j])));
            }
        }
        println!("glTF round trip max error {max:.2e} m");
        assert!(max < 1e-5, "{max}");

        let skin = doc.skins().next().expect("a skin");
        assert_eq!(skin.joints().count(), 22);
        let names: Vec<_> = skin.joints().map(|n| n.name().unwrap().to_string()).collect();
        assert_eq!(names, HUMANML3D.joint_names);
        let anim = doc.animations().next().unwrap();
        assert_eq!(anim.channels().count(), 23, "root translation and 22 rotations");
        let times = anim.samplers().next().unwrap().input();
        assert_eq!(times.max().unwrap().as_array().unwrap()[0].as_f64().unwrap() as f32, 11.0 / 20.0);
    }

    #[test]
    fn the_mesh_is_bound_in_the_rest_pose() {
        let bytes = write_glb(&HUMANML3D, &motion(), 20.0).unwrap();
        let g = gltf::Gltf::from_slice(&bytes).unwrap();
        let blob = g.blob.clone().unwrap();
        let skin = g.skins().next().unwrap();
        let ibm: Vec<[[f32; 4]; 4]> = skin.reader(|_| Some(&blob)).read_inverse_bind_matrices().unwrap().collect();
        // Static node transforms composed down the tree give each joint's bind
        // position; its inverse bind matrix must undo exactly that.
        let mut bind = [[0.0f64; 3]; 22];
        for n in g.nodes().take(22) {
            // Parents precede children in HumanML3D's joint order.
            let t = to_f64(n.transform().decomposed().0);
            bind[n.index()] = add(bind[n.index()], t);
            for c in n.children() {
                bind[c.index()] = bind[n.index()];
            }
        }
        for j in 0..22 {
            let back = [-ibm[j][3][0] as f64, -ibm[j][3][1] as f64, -ibm[j][3][2] as f64];
            assert!(norm(sub(back, bind[j])) < 1e-5, "joint {j}: {back:?} vs {:?}", bind[j]);
        }
        let mesh = g.meshes().next().unwrap();
        let prim = mesh.primitives().next().unwrap();
        let r = prim.reader(|_| Some(&blob));
        assert_eq!(r.read_positions().unwrap().count(), 21 * 6, "six vertices a bone");
        let joints: Vec<[u16; 4]> = r.read_joints(0).unwrap().into_u16().collect();
        assert!(joints.iter().all(|j| j[0] < 22));
        assert_eq!(r.read_indices().unwrap().into_u32().count(), 21 * 8 * 3);
    }

    #[test]
    fn bad_input_is_an_error() {
        let s = &HUMANML3D;
        assert!(matches!(write_glb(s, &[], 20.0), Err(ExportError::NoFrames)));
        assert!(matches!(write_glb(s, &[vec![[0.0; 3]; 21]], 20.0), Err(ExportError::JointCount { got: 21, .. })));
        let mut frames = motion();
        frames[3][7] = [f64::NAN; 3];
        assert!(matches!(write_glb(s, &frames, 20.0), Err(ExportError::NotFinite { frame: 3 })));
        assert!(matches!(write_glb(s, &motion(), 0.0), Err(ExportError::FrameRate(_))));
    }
}
