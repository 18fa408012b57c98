//! The road tracker on a worker thread: a frame's road measurement (every quarter second, two
//! 640-wide flows, about 25 ms) runs while the estimator goes on with the frame's own step and
//! while the stream waits for the next frame, instead of in front of them.
//!
//! Every operation reaches the tracker in the order it was asked for (what the caller says while
//! the worker has the tracker waits until the worker is done), so a recorded drive gives the same
//! result on every run and every machine. The estimate a step reads is the tracker's after the
//! frame before: the step does not wait for its own frame's measurement.

use std::thread::JoinHandle;

use nalgebra::Vector3;

use super::road::{RoadNormalEstimate, RoadNormalTracker};
use crate::core::camera::PinholeCamera;
use crate::core::frame::GrayImage;
use crate::core::geometry::Pose3;

/// What the caller told the tracker while the worker had it.
#[derive(Debug, Clone)]
enum Told {
    StepRoad(Vector3<f64>),
    Motion { previous_from_current: Pose3, dt_s: f64, camera_height: f64 },
    ForgetMotion,
}

/// A [`RoadNormalTracker`] whose frames are measured on a worker thread.
#[derive(Debug)]
pub struct RoadTrackerWorker {
    mount_up_in_camera: Vector3<f64>,
    /// The tracker, while no worker has it.
    tracker: Option<RoadNormalTracker>,
    /// The worker measuring a frame, with the tracker.
    worker: Option<JoinHandle<RoadNormalTracker>>,
    told: Vec<Told>,
    /// The estimate when the tracker last came back.
    estimate: RoadNormalEstimate,
}

impl RoadTrackerWorker {
    /// A tracker for a camera whose road-up direction as mounted is `mount_up_in_camera`.
    pub fn new(mount_up_in_camera: Vector3<f64>) -> Self {
        let tracker = RoadNormalTracker::new(mount_up_in_camera);
        RoadTrackerWorker {
            mount_up_in_camera,
            estimate: tracker.estimate(),
            tracker: Some(tracker),
            worker: None,
            told: Vec::new(),
        }
    }

    /// The tracker back from the worker (waiting for it), with what it was told meanwhile.
    fn settled(&mut self) -> &mut RoadNormalTracker {
        if let Some(worker) = self.worker.take() {
            // A worker that panicked loses the measurements so far, not the stream.
            let tracker = worker.join().unwrap_or_else(|_| {
                tracing::warn!("road tracker worker failed; the road is measured again from the mount");
                RoadNormalTracker::new(self.mount_up_in_camera)
            });
            self.tracker = Some(tracker);
        }
        let tracker = self.tracker.get_or_insert_with(|| RoadNormalTracker::new(self.mount_up_in_camera));
        for told in self.told.drain(..) {
            match told {
                Told::StepRoad(up) => {
                    tracker.add_step_road(&up);
                }
                Told::Motion { previous_from_current, dt_s, camera_height } => {
                    tracker.set_motion(&previous_from_current, dt_s, camera_height)
                }
                Told::ForgetMotion => tracker.forget_motion(),
            }
        }
        self.estimate = tracker.estimate();
        tracker
    }

    /// The estimate with every frame before the one being measured, waiting for the worker.
    pub fn settle(&mut self) -> RoadNormalEstimate {
        self.settled();
        self.estimate
    }

    /// The estimate when the tracker last came back from the worker (what the last step used).
    pub fn estimate(&self) -> RoadNormalEstimate {
        self.estimate
    }

    /// Measures the next frame of the stream ([`RoadNormalTracker::observe`]) on a worker; a
    /// frame the tracker does not sample is let go here, with no thread.
    pub fn observe(&mut self, stamp_ns: i64, image: &GrayImage, camera: &PinholeCamera) {
        let tracker = self.settled();
        if !tracker.is_due(stamp_ns) {
            tracker.observe(stamp_ns, image, camera);
            return;
        }
        let Some(mut tracker) = self.tracker.take() else { return };
        let (image, camera) = (image.clone(), *camera);
        let spawned = std::thread::Builder::new().name("openvo-road".into()).spawn(move || {
            tracker.observe(stamp_ns, &image, &camera);
            tracker
        });
        match spawned {
            Ok(worker) => self.worker = Some(worker),
            // No thread to be had (a system limit): the tracker went with the closure, and the
            // road is measured again from the mount.
            Err(e) => {
                tracing::warn!("road tracker worker not started ({e}); the road is measured again from the mount")
            }
        }
    }

    /// [`RoadNormalTracker::add_step_road`], once the worker is done.
    pub fn add_step_road(&mut self, up_in_camera: &Vector3<f64>) {
        self.told.push(Told::StepRoad(*up_in_camera));
        self.apply_if_idle();
    }

    /// [`RoadNormalTracker::set_motion`], once the worker is done.
    pub fn set_motion(&mut self, previous_from_current: &Pose3, dt_s: f64, camera_height: f64) {
        self.told.push(Told::Motion { previous_from_current: *previous_from_current, dt_s, camera_height });
        self.apply_if_idle();
    }

    /// [`RoadNormalTracker::forget_motion`], once the worker is done.
    pub fn forget_motion(&mut self) {
        self.told.push(Told::ForgetMotion);
        self.apply_if_idle();
    }

    fn apply_if_idle(&mut self) {
        if self.worker.is_none() {
            self.settled();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::{Sequence, SynthConfig};

    /// The worker gives the tracker's own estimates, one frame later.
    #[test]
    fn the_worker_measures_what_the_tracker_measures() {
        let mut config = SynthConfig::default_with_seed(7);
        config.frames = 80;
        config.mount.pitch += 2f64.to_radians();
        let seq = Sequence::new(config).unwrap();
        let up = seq.config.mount.base_from_camera().rotation.inverse() * Vector3::z();
        let (mut direct, mut worker) = (RoadNormalTracker::new(up), RoadTrackerWorker::new(up));
        let mut previous_direct = direct.estimate();
        for k in 0..seq.len() {
            let image = seq.render(k).image;
            let stamp = (seq.stamps[k] * 1e9) as i64;
            // The estimate a step reads: the worker's is the direct tracker's before this frame.
            assert_eq!(worker.settle(), previous_direct, "frame {k}");
            worker.observe(stamp, &image, &seq.camera);
            direct.observe(stamp, &image, &seq.camera);
            if k > 0 {
                let step = seq.world_from_camera[k - 1].inverse() * seq.world_from_camera[k];
                worker.set_motion(&step, 0.1, 1.65);
                direct.set_motion(&step, 0.1, 1.65);
            }
            previous_direct = direct.estimate();
        }
        assert_eq!(worker.settle(), direct.estimate());
        let estimate = direct.estimate();
        assert!(estimate.is_measured(), "the drive measured {} pairs", estimate.pairs);
    }
}
