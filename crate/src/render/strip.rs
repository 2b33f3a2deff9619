//! PNG "film strips" of motions: one row per clip, a few evenly spaced frames
//! per row, each drawn as a stick figure over a ground line, so that one can
//! see at a glance whether a converted or generated walk looks like a walk.

use crate::skeleton::Skeleton;
use tiny_skia::{Color, FillRule, Paint, PathBuilder, Pixmap, Rect, Stroke, Transform};

/// One motion to draw: a title and its frames (each `num_joints` positions,
/// metres, Y up).
pub struct StripRow<'a> {
    pub title: String,
    pub frames: &'a [Vec<[f64; 3]>],
}

/// Orthographic camera direction.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum View {
    /// The Z-Y plane: walking along +Z goes to the right.
    Side,
    /// The X-Y plane, seen from +Z (the figure's left on the image's right).
    Front,
    /// Halfway between `Front` and `Side`.
    ThreeQuarter,
}

#[derive(Debug, Clone)]
pub struct StripOptions {
    /// Frames sampled evenly per row.
    pub panels: usize,
    /// Width and height of one panel in pixels.
    pub panel_size: u32,
    pub view: View,
}

impl Default for StripOptions {
    fn default() -> Self {
        StripOptions { panels: 8, panel_size: 160, view: View::Side }
    }
}

const BG: [u8; 3] = [255, 255, 255];
const LEFT: [u8; 3] = [40, 90, 220];
const RIGHT: [u8; 3] = [220, 50, 50];
const MID: [u8; 3] = [70, 70, 70];
const INK: [u8; 3] = [30, 30, 30];
const GROUND: [u8; 3] = [150, 150, 150];
const SEPARATOR: [u8; 3] = [205, 205, 205];
/// Feet closer than this to the floor are drawn filled (contact).
const CONTACT_HEIGHT: f64 = 0.05;

/// The classic 5×7 font for ASCII 32..=126: five columns per glyph, bit 0 at the top.
const FONT_HEX: &str = concat!(
    "000000000000005f00000007000700147f147f14242a7f2a12231308646236495522500005030000001c2241000041221c00",
    "14083e081408083e080800503000000808080808006060000020100804023e5149453e00427f400042615149462141454b31",
    "1814127f1027454545393c4a49493001710905033649494936064949291e0036360000005636000008142241001414141414",
    "00412214080201510906324979413e7e1111117e7f494949363e414141227f4141221c7f494949417f090909013e4149497a",
    "7f0808087f00417f41002040413f017f081422417f404040407f020c027f7f0408107f3e4141413e7f090909063e4151215e",
    "7f09192946464949493101017f01013f4040403f1f2040201f3f4038403f631408146307087008076151494543007f414100",
    "02040810200041417f0004020102044040404040000102040020545454787f484444383844444420384444487f3854545418",
    "087e0901020c5252523e7f0804047800447d40002040443d007f1028440000417f40007c041804787c080404783844444438",
    "7c14141408081414187c7c080404084854545420043f4440203c4040207c1c2040201c3c4030403c44281028440c5050503c",
    "4464544c44000836410000007f000000413608001008081008",
);
const FONT: [[u8; 5]; 95] = decode_font(FONT_HEX.as_bytes());

const fn decode_font(hex: &[u8]) -> [[u8; 5]; 95] {
    const fn nibble(c: u8) -> u8 {
        if c <= b'9' {
            c - b'0'
        } else {
            c - b'a' + 10
        }
    }
    assert!(hex.len() == 95 * 10);
    let mut out = [[0u8; 5]; 95];
    let mut i = 0;
    while i < 95 * 5 {
        out[i / 5][i % 5] = nibble(hex[2 * i]) << 4 | nibble(hex[2 * i + 1]);
        i += 1;
    }
    out
}

struct Canvas {
    pm: Pixmap,
}

impl Canvas {
    fn paint(rgb: [u8; 3], alpha: u8) -> Paint<'static> {
        let mut p = Paint::default();
        p.set_color(Color::from_rgba8(rgb[0], rgb[1], rgb[2], alpha));
        p.anti_alias = true;
        p
    }

    fn rect(&mut self, x: f32, y: f32, w: f32, h: f32, rgb: [u8; 3]) {
        if let Some(r) = Rect::from_xywh(x, y, w, h) {
            let mut p = Self::paint(rgb, 255);
            p.anti_alias = false;
            self.pm.fill_rect(r, &p, Transform::identity(), None);
        }
    }

    fn line(&mut self, a: (f32, f32), b: (f32, f32), width: f32, rgb: [u8; 3]) {
        let mut pb = PathBuilder::new();
        pb.move_to(a.0, a.1);
        pb.line_to(b.0, b.1);
        if let Some(path) = pb.finish() {
            let stroke = Stroke { width, line_cap: tiny_skia::LineCap::Round, ..Stroke::default() };
            self.pm.stroke_path(&path, &Self::paint(rgb, 255), &stroke, Transform::identity(), None);
        }
    }

    /// A disc, optionally with an outline of another colour.
    fn circle(&mut self, c: (f32, f32), r: f32, fill: Option<[u8; 3]>, ring: Option<([u8; 3], f32)>) {
        let Some(path) = PathBuilder::from_circle(c.0, c.1, r) else { return };
        if let Some(rgb) = fill {
            self.pm.fill_path(&path, &Self::paint(rgb, 255), FillRule::Winding, Transform::identity(), None);
        }
        if let Some((rgb, width)) = ring {
            let stroke = Stroke { width, ..Stroke::default() };
            self.pm.stroke_path(&path, &Self::paint(rgb, 255), &stroke, Transform::identity(), None);
        }
    }

    fn shadow(&mut self, cx: f32, cy: f32, rx: f32, ry: f32) {
        if let Some(path) = Rect::from_xywh(cx - rx, cy - ry, 2.0 * rx, 2.0 * ry).and_then(PathBuilder::from_oval) {
            self.pm.fill_path(&path, &Self::paint([0, 0, 0], 45), FillRule::Winding, Transform::identity(), None);
        }
    }

    /// Draws `text` with the 5×7 font, `scale` pixels per font pixel (others than ASCII as '?').
    fn text(&mut self, x: f32, y: f32, text: &str, scale: f32, rgb: [u8; 3]) {
        for (i, ch) in text.chars().enumerate() {
            let ch = if (' '..='~').contains(&ch) { ch } else { '?' };
            for (col, bits) in FONT[ch as usize - 32].iter().enumerate() {
                for row in (0..7).filter(|r| bits >> r & 1 == 1) {
                    let cx = x + (6 * i + col) as f32 * scale;
                    self.rect(cx, y + row as f32 * scale, scale, scale, rgb);
                }
            }
        }
    }
}

/// Camera direction (from the scene towards the camera) on the ground plane.
fn camera(view: View) -> [f64; 2] {
    let h = std::f64::consts::FRAC_1_SQRT_2;
    match view {
        View::Side => [-1.0, 0.0],
        View::Front => [0.0, 1.0],
        View::ThreeQuarter => [-h, h],
    }
}

/// (horizontal, vertical, depth towards the camera) of a point.
fn project(p: &[f64; 3], cam: [f64; 2]) -> [f64; 3] {
    [p[0] * cam[1] - p[2] * cam[0], p[1], p[0] * cam[0] + p[2] * cam[1]]
}

/// Why a strip could not be drawn or written.
#[derive(Debug, thiserror::Error)]
pub enum StripError {
    #[error("render_strip: {0}")]
    Input(String),
    #[error("render_strip: cannot allocate a {0}x{1} image")]
    Allocate(u32, u32),
    #[error("render_strip: PNG encoding failed: {0}")]
    Png(String),
    #[error("save_strip: cannot write {}: {source}", path.display())]
    Io { path: std::path::PathBuf, source: std::io::Error },
}

fn validate(rows: &[StripRow], skel: &Skeleton, opts: &StripOptions) -> Result<(), StripError> {
    let bad = |m: String| Err(StripError::Input(m));
    if rows.is_empty() {
        return bad("no rows to render".into());
    }
    if opts.panels == 0 || opts.panel_size < 32 {
        return bad(format!("need panels >= 1 and panel_size >= 32, got {} and {}", opts.panels, opts.panel_size));
    }
    let nj = skel.num_joints();
    for (r, row) in rows.iter().enumerate() {
        if row.frames.is_empty() {
            return bad(format!("row {r} ({:?}) has no frames", row.title));
        }
        for (f, frame) in row.frames.iter().enumerate() {
            if frame.len() != nj {
                return bad(format!("row {r} ({:?}) frame {f} has {} joints, expected {nj}", row.title, frame.len()));
            }
            if let Some(j) = frame.iter().position(|p| p.iter().any(|v| !v.is_finite())) {
                return bad(format!("row {r} ({:?}) frame {f} joint {j} has a non-finite position", row.title));
            }
        }
    }
    Ok(())
}

/// Renders one row per motion, `opts.panels` evenly spaced frames per row,
/// as PNG bytes. Each row has one common scale that fits the whole
/// trajectory and the body height (never letting the body shrink below about
/// 60% of the panel height; longer trips then slide the window along with time,
/// the world-fixed ground ticks showing the travel).
pub fn render_strip(rows: &[StripRow], skel: &Skeleton, opts: &StripOptions) -> Result<Vec<u8>, StripError> {
    validate(rows, skel, opts)?;
    let ps = opts.panel_size as f32;
    let scale_txt: f32 = if opts.panel_size >= 240 { 2.0 } else { 1.0 };
    let title_h = (7.0 * scale_txt + 8.0).round();
    let label_h = (7.0 * scale_txt + 6.0).round();
    let row_h = title_h + ps + label_h;
    let width = opts.panels as u32 * opts.panel_size;
    let height = (rows.len() as f32 * row_h) as u32;
    let pm = Pixmap::new(width, height).ok_or(StripError::Allocate(width, height))?;
    let mut cv = Canvas { pm };
    cv.pm.fill(Color::from_rgba8(BG[0], BG[1], BG[2], 255));

    let cam = camera(opts.view);
    let bones: Vec<(usize, usize)> = skel.parents().iter().enumerate().filter_map(|(j, p)| p.map(|p| (p, j))).collect();
    let side = |j: usize| {
        let n = skel.joint_names[j];
        if n.starts_with("left") {
            LEFT
        } else if n.starts_with("right") {
            RIGHT
        } else {
            MID
        }
    };
    let feet: Vec<usize> = skel.feet_left.iter().chain(&skel.feet_right).copied().collect();
    let head = skel.joint_index("head");
    let lw = (ps / 60.0).max(1.5);

    for (r, row) in rows.iter().enumerate() {
        let y0 = r as f32 * row_h;
        let proj: Vec<Vec<[f64; 3]>> = row.frames.iter().map(|f| f.iter().map(|p| project(p, cam)).collect()).collect();
        let (hmin, hmax, vmin, vmax) = proj
            .iter()
            .flatten()
            .fold((f64::INFINITY, f64::NEG_INFINITY, 0.0f64, f64::NEG_INFINITY), |(a, b, c, d), q| {
                (a.min(q[0]), b.max(q[0]), c.min(q[1]), d.max(q[1]))
            });
        let body = (vmax - vmin).max(0.5);
        let margin = (ps * 0.07).round() as f64;
        let (inner_w, inner_h) = (ps as f64 - 2.0 * margin, ps as f64 - 2.0 * margin);
        let hrange = (hmax - hmin).max(0.2);
        let s = (inner_w / hrange).min(inner_h / body).max(0.6 * inner_h / body);
        let window = inner_w / s;
        let nf = row.frames.len();

        // Title, truncated to the row width.
        let max_chars = ((width as f32 - 8.0) / (6.0 * scale_txt)).max(1.0) as usize;
        let title: String = row.title.chars().take(max_chars).collect();
        cv.text(4.0, y0 + 4.0, &title, scale_txt, INK);
        cv.rect(0.0, y0 + row_h - 1.0, width as f32, 1.0, SEPARATOR);

        let n = opts.panels.min(nf);
        for k in 0..n {
            let f = if n == 1 { 0 } else { (k as f64 * (nf - 1) as f64 / (n - 1) as f64).round() as usize };
            let t = if nf > 1 { f as f64 / (nf - 1) as f64 } else { 0.0 };
            let origin = if hrange <= window { (hmin + hmax - window) / 2.0 } else { hmin + (hrange - window) * t };
            let px0 = k as f32 * ps;
            let py0 = y0 + title_h;
            let to_px = |q: &[f64; 3]| {
                (px0 + (margin + (q[0] - origin) * s) as f32, py0 + (margin + inner_h - (q[1] - vmin) * s) as f32)
            };
            if k > 0 {
                cv.rect(px0, py0, 1.0, ps, SEPARATOR);
            }
            // Ground line with ticks every 0.5 m of world position.
            let gy = to_px(&[0.0, 0.0, 0.0]).1;
            cv.rect(px0 + 1.0, gy.round(), ps - 2.0, 1.0, GROUND);
            let mut tick = ((origin - margin / s) / 0.5).ceil() * 0.5;
            while tick <= origin + (inner_w + margin) / s {
                let tx = to_px(&[tick, 0.0, 0.0]).0.round();
                cv.rect(tx, gy.round() + 1.0, 1.0, 3.0, GROUND);
                tick += 0.5;
            }
            let q = &proj[f];
            let pts: Vec<(f32, f32)> = q.iter().map(to_px).collect();
            // Shadow under the figure.
            let (fmin, fmax) =
                q.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p[0]), b.max(p[0])));
            let shadow_rx = ((fmax - fmin) * s / 2.0) as f32 + 3.0;
            cv.shadow(to_px(&[(fmin + fmax) / 2.0, 0.0, 0.0]).0, gy, shadow_rx, (lw * 1.2).max(2.0));
            // Bones, far ones first.
            let mut bones = bones.clone();
            bones.sort_by(|a, b| (q[a.0][2] + q[a.1][2]).total_cmp(&(q[b.0][2] + q[b.1][2])));
            for &(p, j) in &bones {
                cv.line(pts[p], pts[j], lw, side(j));
            }
            if let Some(h) = head {
                cv.circle(pts[h], (0.09 * s) as f32, None, Some((MID, lw)));
            }
            for (j, &pt) in pts.iter().enumerate().filter(|(j, _)| !feet.contains(j)) {
                cv.circle(pt, lw * 0.9, Some(side(j)), None);
            }
            // Feet: filled when in contact with the floor, hollow otherwise.
            for &j in &feet {
                let col = side(j);
                let fill = if row.frames[f][j][1] < CONTACT_HEIGHT { col } else { BG };
                cv.circle(pts[j], lw * 1.4, Some(fill), Some((col, lw * 0.6)));
            }
            let label = f.to_string();
            let lx = px0 + (ps - label.len() as f32 * 6.0 * scale_txt) / 2.0;
            cv.text(lx.round(), py0 + ps + 2.0, &label, scale_txt, INK);
        }
    }
    cv.pm.encode_png().map_err(|e| StripError::Png(e.to_string()))
}

/// [`render_strip`] written to `path`.
pub fn save_strip(
    path: &std::path::Path,
    rows: &[StripRow],
    skel: &Skeleton,
    opts: &StripOptions,
) -> Result<(), StripError> {
    let png = render_strip(rows, skel, opts)?;
    std::fs::write(path, png).map_err(|source| StripError::Io { path: path.into(), source })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::skeleton::HUMANML3D;

    /// Rotation about X by `a`: (x, y cos a - z sin a, y sin a + z cos a).
    fn rot_x(v: [f64; 3], a: f64) -> [f64; 3] {
        [v[0], v[1] * a.cos() - v[2] * a.sin(), v[1] * a.sin() + v[2] * a.cos()]
    }

    /// A walk along +Z (or a stand in place when `speed` is 0), 20 fps.
    fn walk(frames: usize, speed: f64) -> Vec<Vec<[f64; 3]>> {
        let s = &HUMANML3D;
        let offsets = s.target_offsets();
        let parents = s.parents();
        (0..frames)
            .map(|i| {
                let t = i as f64 / 20.0;
                let phase = t * 2.0 * std::f64::consts::PI * 0.9;
                let (a, sin, cos) = (if speed > 0.0 { 1.0 } else { 0.0 }, phase.sin(), phase.cos());
                let mut local = [0.0; 22];
                // Hips swing, the knee of the leg swinging forward bends, the arms swing against the legs.
                (local[1], local[2], local[16], local[17]) =
                    (-0.45 * a * sin, 0.45 * a * sin, 0.36 * a * sin, -0.36 * a * sin);
                (local[4], local[5]) = (0.9 * a * cos.max(0.0), 0.9 * a * (-cos).max(0.0));
                let mut angle = [0.0; 22];
                let mut pos = vec![[0.0; 3]; 22];
                for chain in s.chains {
                    for &j in chain.iter().skip(1) {
                        let p = parents[j].unwrap();
                        let o = rot_x(offsets[j], angle[p]);
                        pos[j] = [pos[p][0] + o[0], pos[p][1] + o[1], pos[p][2] + o[2]];
                        angle[j] = angle[p] + local[j];
                    }
                }
                let floor = [7, 8, 10, 11].iter().map(|&j| pos[j][1]).fold(f64::INFINITY, f64::min);
                pos.iter().map(|p| [p[0], p[1] - floor, p[2] + speed * t]).collect()
            })
            .collect()
    }

    fn is_blue(p: &[u8]) -> bool {
        p[2] > 170 && p[0] < 110 && p[1] < 150
    }
    fn is_red(p: &[u8]) -> bool {
        p[0] > 170 && p[1] < 110 && p[2] < 110
    }

    #[test]
    fn walking_figure_strip() {
        let walk_frames = walk(60, 1.2);
        let stand = walk(40, 0.0);
        let rows = [
            StripRow { title: "synthetic walk +Z, 1.2 m/s".into(), frames: &walk_frames },
            StripRow { title: "standing still".into(), frames: &stand },
        ];
        let opts = StripOptions::default();
        let png = render_strip(&rows, &HUMANML3D, &opts).unwrap();
        let path = std::env::temp_dir().join("salad_strip_test.png");
        std::fs::write(&path, &png).unwrap();
        println!("strip written to {}", path.display());

        let pm = Pixmap::decode_png(&png).unwrap();
        assert_eq!(pm.width(), 8 * 160);
        let row_h = pm.height() / 2;
        assert_eq!(pm.height(), 2 * row_h);
        // Per panel of each row: (non-background pixels, blue, red, x centroid of the coloured ones).
        let stats = |r: u32, k: u32| {
            let (mut ink, mut blue, mut red, mut sx) = (0, 0, 0, 0.0);
            for y in r * row_h..(r + 1) * row_h {
                for x in k * 160..(k + 1) * 160 {
                    let p = pm.pixel(x, y).unwrap();
                    let p = [p.red(), p.green(), p.blue()];
                    ink += (p != BG) as usize;
                    let (b, rd) = (is_blue(&p), is_red(&p));
                    (blue, red) = (blue + b as usize, red + rd as usize);
                    if b || rd {
                        sx += (x - k * 160) as f64;
                    }
                }
            }
            (ink, blue, red, sx / (blue + red) as f64)
        };
        let walk_stats: Vec<_> = (0..8).map(|k| stats(0, k)).collect();
        let centroids: Vec<f64> = walk_stats.iter().map(|s| s.3).collect();
        println!("figure centroids per panel: {centroids:?}");
        for (k, &(ink, blue, red, _)) in walk_stats.iter().enumerate() {
            assert!(ink > 300, "panel {k} looks blank ({ink} pixels)");
            assert!(blue > 20 && red > 20, "panel {k}: blue {blue} red {red}");
        }
        for w in centroids.windows(2) {
            assert!(w[1] > w[0] + 5.0, "figure does not move rightwards: {centroids:?}");
        }
        // The standing row stays in place.
        let stand_c: Vec<f64> = (0..8).map(|k| stats(1, k).3).collect();
        let spread = stand_c.iter().fold(f64::NEG_INFINITY, |a, &b| a.max(b))
            - stand_c.iter().fold(f64::INFINITY, |a, &b| a.min(b));
        assert!(spread < 3.0, "standing figure drifts: {stand_c:?}");
    }

    #[test]
    fn other_views_and_long_walks_render() {
        let long = walk(200, 1.5);
        let short = walk(3, 1.0);
        let rows = [
            StripRow { title: "long walk, ten metres and more".into(), frames: &long },
            StripRow { title: "three frames \u{e9}".into(), frames: &short },
        ];
        for view in [View::Front, View::ThreeQuarter, View::Side] {
            let opts = StripOptions { panels: 6, panel_size: 120, view };
            let png = render_strip(&rows, &HUMANML3D, &opts).unwrap();
            let pm = Pixmap::decode_png(&png).unwrap();
            assert_eq!(pm.width(), 6 * 120);
            let path = std::env::temp_dir().join(format!("salad_strip_{view:?}.png"));
            std::fs::write(&path, &png).unwrap();
            println!("strip written to {}", path.display());
        }
        let path = std::env::temp_dir().join("salad_strip_save.png");
        save_strip(&path, &rows[..1], &HUMANML3D, &StripOptions::default()).unwrap();
        assert!(Pixmap::load_png(&path).is_ok());
    }

    #[test]
    fn bad_input_is_an_error() {
        let opts = StripOptions::default();
        assert!(render_strip(&[], &HUMANML3D, &opts).is_err());
        let mut frames = walk(5, 1.0);
        frames[3].pop();
        let e = render_strip(&[StripRow { title: "short".into(), frames: &frames }], &HUMANML3D, &opts)
            .unwrap_err()
            .to_string();
        assert!(e.contains("row 0") && e.contains("frame 3") && e.contains("21 joints"), "{e}");
        let mut frames = walk(5, 1.0);
        frames[2][7][1] = f64::NAN;
        let ok = walk(5, 1.0);
        let rows = [StripRow { title: "ok".into(), frames: &ok }, StripRow { title: "nan".into(), frames: &frames }];
        let e = render_strip(&rows, &HUMANML3D, &opts).unwrap_err().to_string();
        assert!(e.contains("row 1") && e.contains("frame 2") && e.contains("non-finite"), "{e}");
        let empty: Vec<Vec<[f64; 3]>> = vec![];
        assert!(render_strip(&[StripRow { title: "e".into(), frames: &empty }], &HUMANML3D, &opts).is_err());
    }
}
