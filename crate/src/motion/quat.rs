//! Quaternions `[w, x, y, z]` (Hamilton product) and 3-vectors in f64, with the
//! conventions of HumanML3D's `common/quaternion.py`.

pub type Vec3 = [f64; 3];
pub type Quat = [f64; 4];

pub const IDENTITY: Quat = [1.0, 0.0, 0.0, 0.0];

pub fn add(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
pub fn sub(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
pub fn scale(a: Vec3, s: f64) -> Vec3 {
    [a[0] * s, a[1] * s, a[2] * s]
}
pub fn dot(a: Vec3, b: Vec3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
pub fn cross(a: Vec3, b: Vec3) -> Vec3 {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}
pub fn norm(a: Vec3) -> f64 {
    dot(a, a).sqrt()
}
pub fn normalize(a: Vec3) -> Vec3 {
    scale(a, 1.0 / norm(a))
}
pub fn lerp(a: Vec3, b: Vec3, t: f64) -> Vec3 {
    add(a, scale(sub(b, a), t))
}

pub fn qmul(q: Quat, r: Quat) -> Quat {
    [
        q[0] * r[0] - q[1] * r[1] - q[2] * r[2] - q[3] * r[3],
        q[0] * r[1] + q[1] * r[0] + q[2] * r[3] - q[3] * r[2],
        q[0] * r[2] - q[1] * r[3] + q[2] * r[0] + q[3] * r[1],
        q[0] * r[3] + q[1] * r[2] - q[2] * r[1] + q[3] * r[0],
    ]
}

/// Conjugate: the inverse of a unit quaternion.
pub fn qinv(q: Quat) -> Quat {
    [q[0], -q[1], -q[2], -q[3]]
}

pub fn qnormalize(q: Quat) -> Quat {
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    [q[0] / n, q[1] / n, q[2] / n, q[3] / n]
}

pub fn qdot(a: Quat, b: Quat) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3]
}

/// Rotate v by q: v + 2 (w (u × v) + u × (u × v)).
pub fn qrot(q: Quat, v: Vec3) -> Vec3 {
    let u = [q[1], q[2], q[3]];
    let uv = cross(u, v);
    let uuv = cross(u, uv);
    add(v, scale(add(scale(uv, q[0]), uuv), 2.0))
}

/// Shortest rotation taking v0 to v1. For opposite vectors, where the
/// official formula divides zero by zero, a half turn about an axis
/// perpendicular to v0 is returned.
pub fn qbetween(v0: Vec3, v1: Vec3) -> Quat {
    let v = cross(v0, v1);
    let w = (dot(v0, v0) * dot(v1, v1)).sqrt() + dot(v0, v1);
    let q = [w, v[0], v[1], v[2]];
    let n = qdot(q, q).sqrt();
    if n < 1e-12 * (dot(v0, v0) * dot(v1, v1)).sqrt().max(1e-300) {
        let axis = if v0[0].abs() < 0.9 { [1.0, 0.0, 0.0] } else { [0.0, 1.0, 0.0] };
        let p = normalize(cross(v0, axis));
        return [0.0, p[0], p[1], p[2]];
    }
    qnormalize(q)
}

/// Rotation about +Y by `angle` radians.
pub fn qyaw(angle: f64) -> Quat {
    [(angle / 2.0).cos(), 0.0, (angle / 2.0).sin(), 0.0]
}

/// Row-major 3×3 rotation matrix.
pub fn to_matrix(q: Quat) -> [[f64; 3]; 3] {
    let [r, i, j, k] = q;
    let two_s = 2.0 / qdot(q, q);
    [
        [1.0 - two_s * (j * j + k * k), two_s * (i * j - k * r), two_s * (i * k + j * r)],
        [two_s * (i * j + k * r), 1.0 - two_s * (i * i + k * k), two_s * (j * k - i * r)],
        [two_s * (i * k - j * r), two_s * (j * k + i * r), 1.0 - two_s * (i * i + j * j)],
    ]
}

/// Continuous 6D representation: the first two columns of the matrix.
pub fn to_cont6d(q: Quat) -> [f64; 6] {
    let m = to_matrix(q);
    [m[0][0], m[1][0], m[2][0], m[0][1], m[1][1], m[2][1]]
}

/// Quaternion from a row-major rotation matrix (Shepperd's method).
pub fn from_matrix(m: [[f64; 3]; 3]) -> Quat {
    let tr = m[0][0] + m[1][1] + m[2][2];
    let q = if tr > 0.0 {
        let s = (tr + 1.0).sqrt() * 2.0;
        [0.25 * s, (m[2][1] - m[1][2]) / s, (m[0][2] - m[2][0]) / s, (m[1][0] - m[0][1]) / s]
    } else if m[0][0] > m[1][1] && m[0][0] > m[2][2] {
        let s = (1.0 + m[0][0] - m[1][1] - m[2][2]).sqrt() * 2.0;
        [(m[2][1] - m[1][2]) / s, 0.25 * s, (m[0][1] + m[1][0]) / s, (m[0][2] + m[2][0]) / s]
    } else if m[1][1] > m[2][2] {
        let s = (1.0 + m[1][1] - m[0][0] - m[2][2]).sqrt() * 2.0;
        [(m[0][2] - m[2][0]) / s, (m[0][1] + m[1][0]) / s, 0.25 * s, (m[1][2] + m[2][1]) / s]
    } else {
        let s = (1.0 + m[2][2] - m[0][0] - m[1][1]).sqrt() * 2.0;
        [(m[1][0] - m[0][1]) / s, (m[0][2] + m[2][0]) / s, (m[1][2] + m[2][1]) / s, 0.25 * s]
    };
    qnormalize(q)
}

/// Rotation from an axis (unit) and angle in radians.
pub fn from_axis_angle(axis: Vec3, angle: f64) -> Quat {
    let s = (angle / 2.0).sin();
    [(angle / 2.0).cos(), axis[0] * s, axis[1] * s, axis[2] * s]
}

/// Euler angles in degrees applied in the given axis order (BVH convention:
/// the first channel is the outermost rotation, R = R_a · R_b · R_c).
pub fn from_euler_deg(order: [usize; 3], angles: [f64; 3]) -> Quat {
    let mut q = IDENTITY;
    for (axis, a) in order.iter().zip(angles) {
        let mut e = [0.0; 3];
        e[*axis] = 1.0;
        q = qmul(q, from_axis_angle(e, a.to_radians()));
    }
    q
}

/// Euler angles in degrees for `order` (the inverse of [`from_euler_deg`]),
/// for the orders BVH uses. Works through the matrix, as a standard decomposition.
pub fn to_euler_deg(q: Quat, order: [usize; 3]) -> [f64; 3] {
    let m = to_matrix(q);
    let [a, b, c] = order;
    // Sign of the permutation (a, b, c): +1 for cyclic orders such as XYZ.
    let sign = if (b + 3 - a) % 3 == 1 { 1.0 } else { -1.0 };
    let sb = (sign * m[a][c]).clamp(-1.0, 1.0);
    let theta_b = sb.asin();
    let (theta_a, theta_c) = if sb.abs() < 1.0 - 1e-9 {
        ((-sign * m[b][c]).atan2(m[c][c]), (-sign * m[a][b]).atan2(m[a][a]))
    } else {
        // Gimbal lock: fold the outer angle into the inner one.
        ((sign * m[c][b]).atan2(m[b][b]), 0.0)
    };
    [theta_a.to_degrees(), theta_b.to_degrees(), theta_c.to_degrees()]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: &[f64], b: &[f64], tol: f64) -> bool {
        a.iter().zip(b).all(|(x, y)| (x - y).abs() < tol)
    }

    #[test]
    fn qrot_matches_matrix_and_qbetween_maps_vectors() {
        let q = qnormalize([0.3, -0.2, 0.9, 0.1]);
        let v = [0.5, -1.0, 2.0];
        let m = to_matrix(q);
        let mv = [dot(m[0], v), dot(m[1], v), dot(m[2], v)];
        assert!(close(&qrot(q, v), &mv, 1e-12));
        let a = normalize([1.0, 2.0, 3.0]);
        let b = normalize([-2.0, 0.5, 1.0]);
        assert!(close(&qrot(qbetween(a, b), a), &b, 1e-12));
        // Opposite vectors give a half turn rather than NaN.
        let q = qbetween(a, scale(a, -1.0));
        assert!(close(&qrot(q, a), &scale(a, -1.0), 1e-12));
    }

    #[test]
    fn euler_round_trip_every_order() {
        let orders = [[0, 1, 2], [0, 2, 1], [1, 0, 2], [1, 2, 0], [2, 0, 1], [2, 1, 0]];
        for o in orders {
            let ang = [30.0, -50.0, 120.0];
            let q = from_euler_deg(o, ang);
            let back = to_euler_deg(q, o);
            let q2 = from_euler_deg(o, back);
            assert!(qdot(q, q2).abs() > 1.0 - 1e-10, "order {o:?}: {back:?}");
        }
    }

    #[test]
    fn matrix_round_trip() {
        let q = qnormalize([-0.1, 0.7, -0.6, 0.2]);
        let p = from_matrix(to_matrix(q));
        assert!(qdot(q, p).abs() > 1.0 - 1e-12);
    }
}
