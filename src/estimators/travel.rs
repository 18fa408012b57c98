//! Which way the camera travels. The network was trained on cars driving forward only and takes
//! a car reversing for one driving forward (a drive played backwards: t_err 198 %). The near
//! road's flow says which way it went: it streams towards the camera (down and out in the image)
//! on a step forward and away from it on a step back. Both steps, the network's and the same
//! step backwards, are compared on the pixels of known depth near the camera.

use nalgebra::{Point3, Rotation3, Vector3};

use crate::model::input::{GridCamera, GRID_HEIGHT, GRID_WIDTH};

/// Pixels compared: known depth between these, metres (where the road's flow carries the
/// translation)...
const MIN_DEPTH_M: f32 = 3.0;
const MAX_DEPTH_M: f32 = 30.0;
/// ...and flow less the rotation's shorter than this, grid pixels (the flow's search follows
/// shorter motion well; the near road of a fast step moves further, or out of view).
const MAX_FLOW_PX: f32 = 12.0;
/// A first reversal needs the reversed step to explain the road within this, grid pixels (a car
/// reversing is slow, its road's flow short; where neither way round fits, in a tight turn
/// whose rotation the network has wrong, the road does not say).
const MAX_REVERSED_PX: f64 = 1.5;
/// Every this many grid pixels across and down are compared (the road's flow is smooth).
const PIXEL_STRIDE: usize = 2;
/// Fewer pixels than this is no comparison.
const MIN_PIXELS: usize = 100;
/// Step lengths tried along each direction, metres: from a creep to the network's length
/// doubled (its length is what is least sure when it has the direction wrong: a car reversing
/// at 2 m/s was given 3.3 m forward a 0.2 s pair).
const SHORTEST_STEP_M: f64 = 0.02;
const LENGTHS_TRIED: usize = 12;

/// How well the step's direction and the opposite one explain the near road's flow: the median
/// end-point error of each at the best of the lengths tried, grid pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TravelCheck {
    /// Along the step's direction.
    pub as_given_px: f64,
    /// Along the opposite direction.
    pub reversed_px: f64,
}

impl TravelCheck {
    /// The opposite direction explains the flow clearly better: at most half the error of the
    /// direction given, which is itself more than half a pixel off, and within
    /// [`MAX_REVERSED_PX`]; or, `already_reversing` (the
    /// last pair was: a car changes direction only through standing still), better at all.
    pub fn says_reversed(&self, already_reversing: bool) -> bool {
        if already_reversing {
            self.reversed_px < self.as_given_px
        } else {
            self.as_given_px > 0.5 && self.reversed_px < (0.5 * self.as_given_px).min(MAX_REVERSED_PX)
        }
    }
}

/// The best median end-point errors, over the lengths tried, of steps along the direction of
/// `translation` on the road (`up` its up direction) and against it, with `rotation` (`previous_from_current`) corrected by the
/// small rotation that fits each best (least squares), over the grid
/// pixels of known first-frame depth (`depth`, metres along the optical axis, 0 = unknown)
/// between [`MIN_DEPTH_M`] and [`MAX_DEPTH_M`] whose grid flow (`[u…, v…]`) is shorter than
/// [`MAX_FLOW_PX`]. `None` with too few such pixels or no direction.
pub fn check_travel(
    flow: &[f32],
    depth: &[f32],
    camera: &GridCamera,
    rotation: &Rotation3<f64>,
    translation: &Vector3<f64>,
    up: &Vector3<f64>,
) -> Option<TravelCheck> {
    let n = GRID_WIDTH * GRID_HEIGHT;
    assert_eq!((flow.len(), depth.len()), (2 * n, n), "grid flow and depth");
    // Along the road: the network's direction can be several degrees off it in a tight turn,
    // and a step into or out of the road fits neither way round.
    let up = up.try_normalize(1e-9)?;
    let direction = (translation - up * up.dot(translation)).try_normalize(1e-9)?;
    let current_from_previous = rotation.inverse();
    let (fx, fy, cx, cy) = (camera.fx as f64, camera.fy as f64, camera.cx as f64, camera.cy as f64);
    // Where the point `p` (first frame) is seen after the step with translation `t`, as flow
    // from the pixel (x, y).
    let flow_of = |p: &Point3<f64>, t: &Vector3<f64>, x: f64, y: f64| {
        let q = current_from_previous * (p - t);
        (q.z > 1e-3).then(|| (fx * q.x / q.z + cx - x, fy * q.y / q.z + cy - y))
    };
    // (index, pixel, the point seen there in the first frame), where the flow less the
    // rotation's is short.
    let pixels: Vec<(usize, (f64, f64), Point3<f64>)> = (0..n)
        .filter(|&i| (i % GRID_WIDTH).is_multiple_of(PIXEL_STRIDE) && (i / GRID_WIDTH).is_multiple_of(PIXEL_STRIDE))
        .filter(|&i| depth[i] >= MIN_DEPTH_M && depth[i] <= MAX_DEPTH_M)
        .filter_map(|i| {
            let (x, y) = ((i % GRID_WIDTH) as f64, (i / GRID_WIDTH) as f64);
            let p = Point3::from((camera.ray(x as f32, y as f32) * depth[i]).cast::<f64>());
            let (u, v) = flow_of(&p, &Vector3::zeros(), x, y)?;
            let translational = (flow[i] as f64 - u).hypot(flow[n + i] as f64 - v);
            (translational < MAX_FLOW_PX as f64).then_some((i, (x, y), p))
        })
        .collect();
    if pixels.len() < MIN_PIXELS {
        return None;
    }
    // The flow a small rotation ω adds at each pixel, linear in ω: rows for u and v.
    let rotation_flow: Vec<(Vector3<f64>, Vector3<f64>)> = pixels
        .iter()
        .map(|(_, _, p)| {
            let (xn, yn) = (p.x / p.z, p.y / p.z);
            (
                Vector3::new(fx * xn * yn, -fx * (1.0 + xn * xn), fx * yn),
                Vector3::new(fy * (1.0 + yn * yn), -fy * xn * yn, -fy * xn),
            )
        })
        .collect();
    // The median end-point error of the step with translation `t`, once the rotation is
    // corrected to fit (the network's rotation can be a degree off in a tight turn, which
    // moves every pixel alike and would hide the road's way round).
    let mut residuals = Vec::with_capacity(pixels.len());
    let mut errors = Vec::with_capacity(pixels.len());
    let mut median_error = |t: &Vector3<f64>| -> f64 {
        residuals.clear();
        for &(i, (x, y), p) in &pixels {
            residuals.push(flow_of(&p, t, x, y).map(|(u, v)| (flow[i] as f64 - u, flow[n + i] as f64 - v)));
        }
        let (mut normal, mut rhs) = (nalgebra::Matrix3::zeros(), Vector3::zeros());
        for (r, (ju, jv)) in residuals.iter().zip(&rotation_flow) {
            if let Some((du, dv)) = r {
                normal += ju * ju.transpose() + jv * jv.transpose();
                rhs += ju * *du + jv * *dv;
            }
        }
        let omega = normal.try_inverse().map(|m| m * rhs).unwrap_or_else(Vector3::zeros);
        errors.clear();
        errors.extend(residuals.iter().zip(&rotation_flow).map(|(r, (ju, jv))| match r {
            Some((du, dv)) => (du - ju.dot(&omega)).hypot(dv - jv.dot(&omega)),
            None => f64::INFINITY,
        }));
        let middle = errors.len() / 2;
        *errors.select_nth_unstable_by(middle, f64::total_cmp).1
    };
    let longest = (2.0 * translation.norm()).max(0.5);
    let lengths: Vec<f64> = (0..LENGTHS_TRIED)
        .map(|k| SHORTEST_STEP_M * (longest / SHORTEST_STEP_M).powf(k as f64 / (LENGTHS_TRIED - 1) as f64))
        .collect();
    let mut best =
        |sign: f64| lengths.iter().map(|l| median_error(&(direction * (sign * l)))).fold(f64::INFINITY, f64::min);
    let as_given_px = best(1.0);
    let reversed_px = best(-1.0);
    Some(TravelCheck { as_given_px, reversed_px })
}

#[cfg(test)]
mod tests {
    use nalgebra::Translation3;

    use super::*;
    use crate::core::geometry::Pose3;
    use crate::model::input::road_plane_depth;

    const CAMERA: GridCamera = GridCamera { fx: 95.0, fy: 95.0, cx: 79.5, cy: 47.5 };

    /// The exact grid flow of the road `height` below a level camera stepping by
    /// `previous_from_current`, and the road's depth.
    fn road_flow(previous_from_current: &Pose3, height: f32) -> (Vec<f32>, Vec<f32>) {
        let depth = road_plane_depth(&CAMERA, &Vector3::new(0.0, -1.0, 0.0), height);
        let n = GRID_WIDTH * GRID_HEIGHT;
        let mut flow = vec![0.0; 2 * n];
        let current_from_previous = previous_from_current.inverse();
        for y in 0..GRID_HEIGHT {
            for x in 0..GRID_WIDTH {
                let i = y * GRID_WIDTH + x;
                if depth[i] > 0.0 {
                    let p = (CAMERA.ray(x as f32, y as f32) * depth[i]).cast::<f64>();
                    let q = current_from_previous * Point3::from(p);
                    flow[i] = (CAMERA.fx as f64 * q.x / q.z + CAMERA.cx as f64 - x as f64) as f32;
                    flow[n + i] = (CAMERA.fy as f64 * q.y / q.z + CAMERA.cy as f64 - y as f64) as f32;
                }
            }
        }
        (flow, depth)
    }

    #[test]
    fn the_road_says_which_way_the_camera_travels() {
        for (forward, yaw) in [(1.5, 0.01), (-1.5, 0.01), (0.4, -0.03), (-0.3, 0.02)] {
            let rotation = Rotation3::from_euler_angles(0.002, yaw, 0.0);
            let truth = Pose3::from_parts(Translation3::new(0.02, 0.0, forward), rotation.into());
            let (flow, depth) = road_flow(&truth, 1.65);
            // The network's step: always forward, 30 % long, its rotation a little off.
            let guess = Vector3::new(0.0, 0.0, 1.3 * forward.abs());
            let rotation_guess = Rotation3::from_euler_angles(0.0, yaw + 0.003, 0.0);
            let up = Vector3::new(0.0, -1.0, 0.0);
            let check = check_travel(&flow, &depth, &CAMERA, &rotation_guess, &guess, &up).expect("road in view");
            assert_eq!(check.says_reversed(false), forward < 0.0, "step {forward} m: {check:?}");
            assert_eq!(check.says_reversed(true), forward < 0.0, "step {forward} m: {check:?}");
        }
        let (flow, _) = road_flow(&Pose3::identity(), 1.65);
        let none = check_travel(
            &flow,
            &[0.0; GRID_WIDTH * GRID_HEIGHT],
            &CAMERA,
            &Rotation3::identity(),
            &Vector3::z(),
            &-Vector3::y(),
        );
        assert!(none.is_none(), "no depth, no check");
    }
}
