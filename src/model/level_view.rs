//! The network's view levelled: the pair's grid flow and the road's up direction re-expressed for
//! a virtual camera at the same centre, turned so that the road is level in it (no roll, no
//! pitch), and the network's motion turned back. A rotation about the camera centre needs no
//! depth, so the flow of the virtual camera follows from the real one exactly (up to resampling,
//! and the thin border the virtual view sees beyond the real one); the network then always sees
//! the mount it was trained around, however the camera sits (the training's mounts: pitch ±4°,
//! roll ±2°).

use nalgebra::{Matrix3, Rotation3, Vector3};

use super::input::{GridCamera, GRID_HEIGHT, GRID_WIDTH};

/// The level road's up direction in the optical frame (x right, y down, z forward).
pub fn level_up() -> Vector3<f64> {
    -Vector3::y()
}

/// The smallest rotation taking the road's `up` (optical frame) to [`level_up`]: virtual
/// coordinates are this rotation times real ones. `None` for an up direction pointing more
/// than 60° away from the level one (not a road under a forward camera).
pub fn levelling_rotation(up: &Vector3<f64>) -> Option<Rotation3<f64>> {
    let up = up.try_normalize(1e-9)?;
    if up.dot(&level_up()) < 0.5 {
        return None;
    }
    Rotation3::rotation_between(&up, &level_up())
}

/// Bilinear sample of channel-major grid flow `[u…, v…]` at `(x, y)`, clamped to the grid.
fn sample_flow(flow: &[f32], x: f32, y: f32) -> (f32, f32) {
    let n = GRID_WIDTH * GRID_HEIGHT;
    let x = x.clamp(0.0, (GRID_WIDTH - 1) as f32);
    let y = y.clamp(0.0, (GRID_HEIGHT - 1) as f32);
    let (x0, y0) = (x.floor() as usize, y.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(GRID_WIDTH - 1), (y0 + 1).min(GRID_HEIGHT - 1));
    let (fx, fy) = (x - x0 as f32, y - y0 as f32);
    let at = |c: usize, xx: usize, yy: usize| flow[c * n + yy * GRID_WIDTH + xx];
    let lerp = |c: usize| {
        let top = at(c, x0, y0) * (1.0 - fx) + at(c, x1, y0) * fx;
        let bottom = at(c, x0, y1) * (1.0 - fx) + at(c, x1, y1) * fx;
        top * (1.0 - fy) + bottom * fy
    };
    (lerp(0), lerp(1))
}

/// The grid flow `[u…, v…]` of a camera with intrinsics `camera` as seen by the virtual camera
/// `virtual_from_real` (same centre, same intrinsics). Virtual pixels whose ray falls outside
/// the real grid take the flow of the nearest real border pixel.
pub fn rotate_grid_flow(flow: &[f32], camera: &GridCamera, virtual_from_real: &Rotation3<f64>) -> Vec<f32> {
    let n = GRID_WIDTH * GRID_HEIGHT;
    assert_eq!(flow.len(), 2 * n, "grid flow");
    let q: Matrix3<f32> = virtual_from_real.matrix().cast();
    let qt = q.transpose();
    let mut out = vec![0.0f32; 2 * n];
    for y in 0..GRID_HEIGHT {
        for x in 0..GRID_WIDTH {
            let i = y * GRID_WIDTH + x;
            let flowed = camera.project(&(qt * camera.ray(x as f32, y as f32))).and_then(|p0| {
                let (du, dv) = sample_flow(flow, p0.x, p0.y);
                camera.project(&(q * camera.ray(p0.x + du, p0.y + dv)))
            });
            if let Some(p1) = flowed {
                out[i] = p1.x - x as f32;
                out[n + i] = p1.y - y as f32;
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    const CAMERA: GridCamera = GridCamera { fx: 95.0, fy: 95.0, cx: 79.5, cy: 47.5 };

    /// The grid flow of a camera stepping by (`rotation`, `t`) (previous from current) in front
    /// of the plane `{p : normal · p = depth}` (previous frame).
    fn wall_flow(
        camera: &GridCamera,
        rotation: &Rotation3<f32>,
        t: &Vector3<f32>,
        depth: f32,
        normal: &Vector3<f32>,
    ) -> Vec<f32> {
        let n = GRID_WIDTH * GRID_HEIGHT;
        let mut out = vec![0.0; 2 * n];
        for y in 0..GRID_HEIGHT {
            for x in 0..GRID_WIDTH {
                let ray = camera.ray(x as f32, y as f32);
                // The point on the plane {p : normal·p = depth} along the ray, in the previous
                // frame, then in the current one (current_from_previous = inverse of the step).
                let p = ray * (depth / normal.dot(&ray));
                let pc = rotation.inverse() * (p - t);
                let px = camera.project(&pc).unwrap();
                out[y * GRID_WIDTH + x] = px.x - x as f32;
                out[n + y * GRID_WIDTH + x] = px.y - y as f32;
            }
        }
        out
    }

    #[test]
    fn the_levelling_rotation_takes_the_road_up_to_level() {
        let roll = Rotation3::from_axis_angle(&Vector3::z_axis(), 3f64.to_radians());
        let pitch = Rotation3::from_axis_angle(&Vector3::x_axis(), -5f64.to_radians());
        let up = pitch * roll * level_up();
        let q = levelling_rotation(&up).unwrap();
        assert!((q * up - level_up()).norm() < 1e-12);
        // The smallest such rotation: by the angle between the two.
        assert!((q.angle() - up.angle(&level_up())).abs() < 1e-12);
        assert!(levelling_rotation(&Vector3::z()).is_none(), "an up along the optical axis is no road");
    }

    #[test]
    fn the_rotated_flow_is_the_flow_the_virtual_camera_sees() {
        // A camera rolled and pitched moving over a plane; the same motion seen by a virtual
        // camera turned by q: its flow computed directly must match the real flow rotated.
        let q = Rotation3::from_axis_angle(&Vector3::z_axis(), 3f64.to_radians())
            * Rotation3::from_axis_angle(&Vector3::x_axis(), 2f64.to_radians());
        let qf: Rotation3<f32> = q.cast();
        let rotation = Rotation3::from_euler_angles(0.004, 0.03, -0.002);
        let t = Vector3::new(0.05, -0.02, 1.2);
        let normal = Vector3::new(0.1, -0.2, 1.0).normalize();
        let real = wall_flow(&CAMERA, &rotation, &t, 12.0, &normal);
        // In virtual coordinates: the step conjugated, the plane's normal turned.
        let virtual_rotation = qf * rotation * qf.inverse();
        let expected = wall_flow(&CAMERA, &virtual_rotation, &(qf * t), 12.0, &(qf * normal));
        let got = rotate_grid_flow(&real, &CAMERA, &q);
        let n = GRID_WIDTH * GRID_HEIGHT;
        // Away from the border the virtual view sees beyond the real one (3° ≈ 5 grid pixels).
        let mut worst = 0.0f32;
        for y in 8..GRID_HEIGHT - 8 {
            for x in 8..GRID_WIDTH - 8 {
                let i = y * GRID_WIDTH + x;
                worst = worst.max((got[i] - expected[i]).abs()).max((got[n + i] - expected[n + i]).abs());
            }
        }
        // The plane's flow is smooth: bilinear resampling of it is accurate to a few hundredths.
        assert!(worst < 0.03, "worst flow difference {worst} px");
        // And the identity leaves the flow as it is.
        let same = rotate_grid_flow(&real, &CAMERA, &Rotation3::identity());
        assert!(same.iter().zip(&real).all(|(a, b)| (a - b).abs() < 1e-4));
    }
}
