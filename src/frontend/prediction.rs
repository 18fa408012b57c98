//! The flow a predicted step would cause: road pixels at the ground plane's depth, the rest (and
//! the road beyond `max_depth`) at that depth — the view of a car on a road, which the dense flow
//! then only corrects.

use crate::priors::flow::FlowField;
use crate::window::problem::{Ground, Intrinsics, PoseState, MIN_DEPTH};
use rayon::prelude::*;

/// The flow from the previous image to the next of a camera moving by `step`
/// (`previous_from_current`) over `ground`, every pixel at the ground's depth where its ray meets
/// it nearer than `max_depth` metres, else at `max_depth`.
pub fn predicted_flow(
    width: usize,
    height: usize,
    intrinsics: &Intrinsics,
    step: &PoseState,
    ground: &Ground,
    max_depth: f64,
) -> FlowField {
    let (mut u, mut v) = (vec![0.0; width * height], vec![0.0; width * height]);
    let back = step.rotation.transpose();
    let k = intrinsics;
    // The bearing's x by column and y by row, and one division a pixel for its ground depth and
    // one for its projection ([`Intrinsics::bearing`], [`Intrinsics::project`] took five: this
    // loop was 8 % of a frame's CPU time).
    let columns: Vec<f64> = (0..width).map(|x| (x as f64 - k.cx) / k.fx).collect();
    let up = ground.up;
    let rows = u.par_chunks_mut(width.max(1)).zip(v.par_chunks_mut(width.max(1)));
    rows.enumerate().for_each(|(y, (row_u, row_v))| {
        let by = (y as f64 - k.cy) / k.fy;
        let row_up = up.y * by + up.z;
        for (x, (du, dv)) in row_u.iter_mut().zip(row_v.iter_mut()).enumerate() {
            let bearing = nalgebra::Vector3::new(columns[x], by, 1.0);
            let along_up = up.x * bearing.x + row_up;
            let depth = if along_up < 0.0 { (ground.height / -along_up).min(max_depth) } else { max_depth };
            let seen = back * (bearing * depth - step.translation);
            if seen.z > MIN_DEPTH {
                let inverse_z = 1.0 / seen.z;
                let q = (k.fx * seen.x * inverse_z + k.cx, k.fy * seen.y * inverse_z + k.cy);
                (*du, *dv) = ((q.0 - x as f64) as f32, (q.1 - y as f64) as f32);
            }
        }
    });
    FlowField { width, height, u, v }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix3, Vector3};

    #[test]
    fn a_road_pixel_moves_as_the_ground_under_a_forward_step() {
        let k = Intrinsics { fx: 100.0, fy: 100.0, cx: 50.0, cy: 30.0 };
        let ground = Ground::new(Vector3::new(0.0, -1.0, 0.0), 1.5, Vector3::z());
        let step = PoseState { rotation: Matrix3::identity(), translation: Vector3::new(0.0, 0.0, 1.0) };
        let flow = predicted_flow(100, 60, &k, &step, &ground, 50.0);
        // Row 45: 15 px below the horizon, ground 10 m ahead; 1 m on it is at 9 m: row 46.67.
        let (du, dv) = flow.at(50, 45);
        assert!(du.abs() < 1e-4 && (dv - (1.5 / 9.0 * 100.0 - 15.0) as f32).abs() < 1e-3, "{du} {dv}");
        // Above the horizon the far depth: 1 m of 50 m, a pixel 20 px out moves 20/49 px.
        let (du, _) = flow.at(70, 10);
        assert!((du - 20.0 / 49.0).abs() < 1e-3, "{du}");
    }
}
