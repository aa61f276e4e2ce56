//! Shared fixture of the update benchmark and the instruction-count example: a warmed-up
//! 3-camera tracker and its next observation.

use fusion_center::{FilterConfig, Tracker};
use nalgebra::Vector3;
use protocol::geometry::{bearing_range, world_from_cam_from_ypr, CameraPose};
use protocol::observation::quaternion_to_wxyz;
use protocol::tilt::{image_tilt, thrust_direction};
use protocol::{CameraId, CaptureTime, Detection, Measured, Observation, Seq};

pub const T0: i64 = 1_800_000_000_000_000_000;

pub fn observation(cam: usize, seq: u64, t_ns: i64, p: &Vector3<f64>) -> Observation {
    let centre = Vector3::new(0.0, 0.0, -30.0);
    let c = [
        Vector3::new(-100.0, 0.0, -1.0),
        Vector3::new(0.0, -100.0, -1.0),
        Vector3::new(80.0, 60.0, -1.0),
    ][cam];
    let d = centre - c;
    let pose = CameraPose::new(
        c,
        world_from_cam_from_ypr(d.y.atan2(d.x), (-d.z).atan2(d.x.hypot(d.y)), 0.0),
    );
    let p_cam = pose.cam_from_world(p);
    let b = bearing_range(&p_cam);
    let a = Vector3::new(1.0, -0.5, 0.0);
    let tilt = image_tilt(
        &pose.dir_cam_from_world(&thrust_direction(&a, &Vector3::zeros(), 0.0)),
        &p_cam,
    );
    Observation {
        camera: CameraId::new(format!("cam{cam}")),
        seq: Seq(seq),
        t_capture: CaptureTime(t_ns),
        cam_position: c.into(),
        world_from_cam: quaternion_to_wxyz(&pose.world_from_cam),
        detections: vec![Detection {
            az: Measured::new(b.az, 1e-3),
            el: Measured::new(b.el, 1e-3),
            range: Some(Measured::new(b.range, 2.0)),
            roll: Some(Measured::new(tilt.roll, 0.035)),
            pitch: Some(Measured::new(tilt.pitch, 0.035)),
            pitch_abs: None,
            confidence: 0.9,
            class: protocol::ObjectClass::Uav,
        }],
    }
}

/// Three seconds of a target flying along north, one observation per 11 ms from the three
/// cameras in turn, given to `process`; returns the time of the next observation.
fn warm_up(mut process: impl FnMut(&Observation)) -> i64 {
    let mut t = T0;
    for k in 0..90u64 {
        let p = Vector3::new(0.1 * k as f64, 0.0, -30.0);
        process(&observation((k % 3) as usize, k, t, &p));
        t += 11_111_111;
    }
    t
}

/// A tracker after [`warm_up`].
#[allow(dead_code)] // used by the update benchmark and the example
pub fn warmed_up(cfg: FilterConfig) -> (Tracker, i64) {
    let mut tr = Tracker::new(cfg).expect("valid config");
    let t = warm_up(|o| {
        tr.process(o).expect("valid observation");
    });
    (tr, t)
}

/// The same warm-up through the joint 3-model IMM bank (`model = "imm"`).
#[allow(dead_code)] // used by the update benchmark and the example's `imm` mode
pub fn imm_warmed_up(cfg: FilterConfig) -> (fusion_center::imm::ImmTracker, i64) {
    use fusion_center::imm::ImmTracker;
    let mut bank = ImmTracker::new(cfg).expect("valid config");
    let t = warm_up(|o| {
        bank.process(o).expect("valid observation");
    });
    (bank, t)
}

/// Times `step` on a fresh clone of `state` per iteration (the clone is made outside the
/// timing): every benchmark of one tracker step.
#[allow(dead_code)] // used by the benchmarks, not the example
pub fn bench_step<T: Clone, R>(
    c: &mut criterion::Criterion,
    name: &str,
    state: &T,
    size: criterion::BatchSize,
    step: impl Fn(&mut T) -> R,
) {
    c.bench_function(name, |b| {
        b.iter_batched(
            || state.clone(),
            |mut s| {
                std::hint::black_box(step(&mut s));
                s
            },
            size,
        )
    });
}
