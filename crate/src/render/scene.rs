//! The page's 3-D view (wasm32): a motion's skeleton drawn with three-d on a
//! WebGL2 canvas — bones and joints (left blue, right orange) over a ground
//! grid with a shadow from a directional light, and an orbit camera that
//! follows the root.
//!
//! ```js
//! const r = new Renderer(canvas);
//! r.setMotion(motion);          // what Generator.generate() returns (or null)
//! r.setFrame(12.5);             // fractional frames interpolate
//! r.orbit(dx, dy); r.zoom(dy);  // from pointer / wheel events
//! r.draw();
//! ```

use crate::wasm::js_error;
use crate::wasm::motion_js::motion_from_js;
use crate::HUMANML3D;
use three_d::*;
use wasm_bindgen::prelude::*;
use wasm_bindgen::JsCast;

const LEFT: [usize; 8] = [1, 4, 7, 10, 13, 16, 18, 20];
const RIGHT: [usize; 8] = [2, 5, 8, 11, 14, 17, 19, 21];

fn side_color(j: usize) -> Srgba {
    if LEFT.contains(&j) {
        Srgba::new(70, 130, 230, 255)
    } else if RIGHT.contains(&j) {
        Srgba::new(240, 140, 50, 255)
    } else {
        Srgba::new(200, 200, 205, 255)
    }
}

#[wasm_bindgen]
pub struct Renderer {
    canvas: web_sys::HtmlCanvasElement,
    context: Context,
    camera: Camera,
    ground: Gm<Mesh, PhysicalMaterial>,
    grid: Gm<InstancedMesh, ColorMaterial>,
    bones: Gm<InstancedMesh, PhysicalMaterial>,
    joints: Gm<InstancedMesh, PhysicalMaterial>,
    ambient: AmbientLight,
    sun: DirectionalLight,
    parents: Vec<Option<usize>>,
    motion: Vec<f32>,
    frames: usize,
    frame: f64,
    yaw: f32,
    pitch: f32,
    distance: f32,
    follow: bool,
}

fn grid_lines() -> Instances {
    let mut t = Vec::new();
    for i in -10..=10 {
        let o = i as f32 * 0.5;
        t.push(Mat4::from_translation(vec3(o, 0.001, 0.0)) * Mat4::from_nonuniform_scale(0.006, 0.001, 5.0));
        t.push(Mat4::from_translation(vec3(0.0, 0.001, o)) * Mat4::from_nonuniform_scale(5.0, 0.001, 0.006));
    }
    Instances { transformations: t, ..Default::default() }
}

/// A cylinder (three-d's runs along x over [0, 1], radius 1) from a to b.
fn bone(a: Vec3, b: Vec3, r: f32) -> Mat4 {
    let d = b - a;
    let len = d.magnitude().max(1e-6);
    let rot: Mat4 = Quat::from_arc(vec3(1.0, 0.0, 0.0), d / len, None).into();
    Mat4::from_translation(a) * rot * Mat4::from_nonuniform_scale(len, r, r)
}

#[wasm_bindgen]
impl Renderer {
    /// A renderer drawing into `canvas` (its WebGL2 context).
    #[wasm_bindgen(constructor)]
    pub fn new(canvas: web_sys::HtmlCanvasElement) -> Result<Renderer, JsValue> {
        let gl = canvas
            .get_context("webgl2")
            .map_err(|_| js_error("could not get a WebGL2 context from the canvas"))?
            .ok_or_else(|| js_error("this browser has no WebGL2, which the 3-D view needs"))?
            .dyn_into::<web_sys::WebGl2RenderingContext>()
            .map_err(|_| js_error("the canvas did not give a WebGL2 context"))?;
        // three-d takes an Arc; the page's one thread never shares it.
        #[allow(clippy::arc_with_non_send_sync)]
        let gl = std::sync::Arc::new(context::Context::from_webgl2_context(gl));
        let context = Context::from_gl_context(gl).map_err(|e| js_error(format!("WebGL2 did not start: {e}")))?;
        let (w, h) = (canvas.width().max(1), canvas.height().max(1));
        let camera = Camera::new_perspective(
            Viewport::new_at_origo(w, h),
            vec3(3.0, 2.0, 3.0),
            vec3(0.0, 0.9, 0.0),
            vec3(0.0, 1.0, 0.0),
            degrees(45.0),
            0.05,
            100.0,
        );
        let mut ground = Gm::new(
            Mesh::new(&context, &CpuMesh::square()),
            PhysicalMaterial::new_opaque(
                &context,
                &CpuMaterial {
                    albedo: Srgba::new(235, 235, 238, 255),
                    roughness: 0.9,
                    metallic: 0.0,
                    ..Default::default()
                },
            ),
        );
        ground.set_transformation(Mat4::from_angle_x(degrees(-90.0)) * Mat4::from_scale(5.0));
        let grid = Gm::new(
            InstancedMesh::new(&context, &grid_lines(), &CpuMesh::cube()),
            ColorMaterial { color: Srgba::new(170, 172, 180, 255), ..Default::default() },
        );
        let mat = |c: &Context| {
            PhysicalMaterial::new_opaque(
                c,
                &CpuMaterial { albedo: Srgba::WHITE, roughness: 0.6, metallic: 0.0, ..Default::default() },
            )
        };
        let empty = Instances { transformations: vec![], colors: Some(vec![]), ..Default::default() };
        let bones = Gm::new(InstancedMesh::new(&context, &empty, &CpuMesh::cylinder(12)), mat(&context));
        let joints = Gm::new(InstancedMesh::new(&context, &empty, &CpuMesh::sphere(12)), mat(&context));
        let ambient = AmbientLight::new(&context, 0.45, Srgba::WHITE);
        let sun = DirectionalLight::new(&context, 2.2, Srgba::WHITE, vec3(-0.4, -1.0, -0.3));
        Ok(Renderer {
            canvas,
            context,
            camera,
            ground,
            grid,
            bones,
            joints,
            ambient,
            sun,
            parents: HUMANML3D.parents(),
            motion: vec![],
            frames: 0,
            frame: 0.0,
            yaw: 0.6,
            pitch: 0.35,
            distance: 4.5,
            follow: true,
        })
    }

    /// Show this motion (an object from generate()), or nothing for `null`.
    #[wasm_bindgen(js_name = setMotion)]
    pub fn set_motion(
        &mut self,
        #[wasm_bindgen(unchecked_param_type = "Motion | null")] motion: JsValue,
    ) -> Result<(), JsValue> {
        if motion.is_null() || motion.is_undefined() {
            self.motion.clear();
            self.frames = 0;
        } else {
            let m = motion_from_js(&motion)?;
            self.motion = m.joints;
            self.frames = m.frames;
        }
        self.frame = 0.0;
        Ok(())
    }

    /// Frames of the current motion (0 without one).
    #[wasm_bindgen(getter)]
    pub fn frames(&self) -> u32 {
        self.frames as u32
    }

    /// Go to a (fractional) frame; clamped to the motion.
    #[wasm_bindgen(js_name = setFrame)]
    pub fn set_frame(&mut self, frame: f64) {
        let last = self.frames.saturating_sub(1) as f64;
        self.frame = if frame.is_finite() { frame.clamp(0.0, last) } else { 0.0 };
    }

    /// Turn the camera around its target (radians).
    pub fn orbit(&mut self, dx: f32, dy: f32) {
        self.yaw += dx;
        self.pitch = (self.pitch + dy).clamp(-0.05, 1.45);
    }

    /// Move the camera closer (negative) or further (positive).
    pub fn zoom(&mut self, delta: f32) {
        self.distance = (self.distance * (1.0 + delta * 0.1)).clamp(1.0, 20.0);
    }

    /// The joint drawn nearest to canvas pixel (`x`, `y`) from the top left, as
    /// the last `draw` placed it, if one is within `radius` pixels: what a
    /// click on the figure points at.
    pub fn pick(&self, x: f32, y: f32, radius: f32) -> Option<u32> {
        let h = self.canvas.height().max(1) as f32;
        self.pose()
            .iter()
            .enumerate()
            .map(|(j, p)| {
                let q = self.camera.pixel_at_position(*p);
                (j, (q.x - x).hypot(h - q.y - y))
            })
            .filter(|&(_, d)| d <= radius)
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(j, _)| j as u32)
    }

    /// Whether the camera follows the root across the floor.
    #[wasm_bindgen(js_name = setFollow)]
    pub fn set_follow(&mut self, follow: bool) {
        self.follow = follow;
    }

    fn pose(&self) -> Vec<Vec3> {
        if self.frames == 0 {
            return vec![];
        }
        let f0 = self.frame.floor() as usize;
        let f1 = (f0 + 1).min(self.frames - 1);
        let a = (self.frame - f0 as f64) as f32;
        (0..22)
            .map(|j| {
                let p = |f: usize| {
                    let o = (f * 22 + j) * 3;
                    vec3(self.motion[o], self.motion[o + 1], self.motion[o + 2])
                };
                p(f0) * (1.0 - a) + p(f1) * a
            })
            .collect()
    }

    /// Draw the current frame; the canvas's size is read each time.
    pub fn draw(&mut self) -> Result<(), JsValue> {
        let (w, h) = (self.canvas.width().max(1), self.canvas.height().max(1));
        self.camera.set_viewport(Viewport::new_at_origo(w, h));
        let pose = self.pose();
        let root = if self.follow { pose.first().copied().unwrap_or(vec3(0.0, 0.9, 0.0)) } else { vec3(0.0, 0.9, 0.0) };
        let target = vec3(root.x, 0.9, root.z);
        let offset = vec3(self.yaw.sin() * self.pitch.cos(), self.pitch.sin(), self.yaw.cos() * self.pitch.cos())
            * self.distance;
        self.camera.set_view(target + offset, target, vec3(0.0, 1.0, 0.0));
        let mut bt = Vec::new();
        let mut bc = Vec::new();
        for (j, p) in self.parents.iter().enumerate() {
            if let (Some(p), true) = (p, j < pose.len()) {
                bt.push(bone(pose[*p], pose[j], 0.025));
                bc.push(side_color(j));
            }
        }
        self.bones.set_instances(&Instances { transformations: bt, colors: Some(bc), ..Default::default() });
        let jt: Vec<Mat4> = pose
            .iter()
            .enumerate()
            .map(|(j, p)| Mat4::from_translation(*p) * Mat4::from_scale(if j == 15 { 0.09 } else { 0.04 }))
            .collect();
        let jc: Vec<Srgba> = (0..pose.len()).map(side_color).collect();
        self.joints.set_instances(&Instances { transformations: jt, colors: Some(jc), ..Default::default() });
        // Keep the ground under the figure as it walks.
        let gx = (root.x / 0.5).round() * 0.5;
        let gz = (root.z / 0.5).round() * 0.5;
        self.ground.set_transformation(
            Mat4::from_translation(vec3(gx, 0.0, gz)) * Mat4::from_angle_x(degrees(-90.0)) * Mat4::from_scale(5.0),
        );
        self.grid.set_transformation(Mat4::from_translation(vec3(gx, 0.0, gz)));
        if pose.is_empty() {
            self.sun.clear_shadow_map();
        } else {
            self.sun
                .generate_shadow_map(1024, [&self.bones.geometry, &self.joints.geometry])
                .map_err(|e| js_error(format!("{e}")))?;
        }
        let objects: [&dyn Object; 4] = [&self.ground, &self.grid, &self.bones, &self.joints];
        RenderTarget::screen(&self.context, w, h)
            .clear(ClearState::color_and_depth(0.97, 0.97, 0.98, 1.0, 1.0))
            .render(&self.camera, objects, &[&self.ambient, &self.sun]);
        Ok(())
    }
}
