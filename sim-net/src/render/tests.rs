use super::*;
use crate::scenario::Scenario;
use crate::simulate::simulate;
use opencv::core::{Mat, Point, Vector};
use opencv::imgproc;
use opencv::videoio::{VideoCapture, CAP_ANY, CAP_PROP_FRAME_COUNT};
use protocol::geometry::{bearing_range, world_from_cam_from_ypr, CameraModel};
use rand::SeedableRng;
use std::path::Path;

fn scenario(name: &str) -> Scenario {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("scenarios")
        .join(name);
    Scenario::load(&path).unwrap_or_else(|e| panic!("{e}"))
}

/// A fresh, empty folder under the system temp dir for one test.
fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("sim-net-render-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn grey(mat: &Mat) -> Mat {
    let mut g = Mat::default();
    imgproc::cvt_color(mat, &mut g, imgproc::COLOR_BGR2GRAY, 0).unwrap();
    g
}

/// Binary mask (255) of the pixels darker than `level`.
fn dark_mask(mat: &Mat, level: f64) -> Mat {
    let mut m = Mat::default();
    imgproc::threshold(&grey(mat), &mut m, level, 255.0, imgproc::THRESH_BINARY_INV).unwrap();
    m
}

fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ u64::from(*b)).wrapping_mul(0x0100_0000_01b3)
    })
}

/// Angle difference modulo π, in `[0, π/2]`.
fn angle_diff_half_turn(a: f64, b: f64) -> f64 {
    protocol::angle::wrap_half_pi(a - b).abs()
}

#[test]
fn occlusion_parses_and_rejects_bad_windows() {
    let o: Occlusion = "12.0:14.5".parse().unwrap();
    assert_eq!(
        o,
        Occlusion {
            start_s: 12.0,
            end_s: 14.5
        }
    );
    assert!(o.contains(12.0) && o.contains(14.4) && !o.contains(14.5) && !o.contains(11.9));
    for bad in ["12", "14:12", "a:3", "1:inf", "3:3"] {
        assert!(bad.parse::<Occlusion>().is_err(), "{bad}");
    }
}

/// Measures the drone's box the way a labeling pipeline would (plain background, threshold
/// halfway, largest contour, `min_area_rect`): errors of the centre (px), long and short sides
/// (px) and angle (deg, modulo 180°) against the shape.
fn box_errors(shape: &DroneShape) -> [f64; 4] {
    let (bg, fg) = (200.0f32, 50.0f32);
    let mut c = Canvas::new(200, 200, [bg; 3]);
    draw_drone(&mut c, shape, fg);
    let mask = dark_mask(&c.to_mat().unwrap(), f64::from(bg + fg) / 2.0);
    let mut contours: Vector<Vector<Point>> = Vector::new();
    imgproc::find_contours(
        &mask,
        &mut contours,
        imgproc::RETR_EXTERNAL,
        imgproc::CHAIN_APPROX_NONE,
        Point::new(0, 0),
    )
    .unwrap();
    assert_eq!(contours.len(), 1, "one connected silhouette: {shape:?}");
    let contour = contours.get(0).unwrap();
    let rect = imgproc::min_area_rect(&contour).unwrap();
    let (w, h) = (f64::from(rect.size.width), f64::from(rect.size.height));
    let mut angle = f64::from(rect.angle).to_radians();
    let (long, short) = if w >= h {
        (w, h)
    } else {
        angle += std::f64::consts::FRAC_PI_2;
        (h, w)
    };
    // `min_area_rect` spans the centres of the boundary pixels; the silhouette reaches about
    // half a pixel beyond them on each side.
    let (long, short) = (long + 1.0, short + 1.0);
    [
        (f64::from(rect.center.x) - shape.cx).hypot(f64::from(rect.center.y) - shape.cy),
        (long - shape.long_side()).abs(),
        (short - shape.short_side()).abs(),
        angle_diff_half_turn(angle, shape.roll).to_degrees(),
    ]
}

/// The silhouette's tight oriented box is `W × H` at the roll angle: centre within 0.5 px,
/// sides within 1 px, angle within 2°.
#[test]
fn drawn_drone_has_the_labeling_box() {
    for &s in &[20.0, 27.3, 41.0, 64.0] {
        for &r in &[0.0, 0.37, -1.1, 0.785, 1.3] {
            for &q in &[0.0, 0.45, -1.2] {
                let shape = DroneShape::flat(100.3, 99.6, s, r, f64::abs(q));
                let e = box_errors(&shape);
                let ctx = format!("s {s} r {r} q {q}: errors {e:?}");
                assert!(e[0] <= 0.5, "centre, {ctx}");
                assert!(e[1] <= 1.0, "long side, {ctx}");
                assert!(e[2] <= 1.0, "short side, {ctx}");
                assert!(e[3] <= 2.0, "angle, {ctx}");
            }
        }
    }
}

/// Over all angles the measured box stays within the pixel quantisation of `min_area_rect`:
/// a small box a few degrees off an image axis snaps to the axis (atan(1/W) = 2.9° at
/// W = 20 px), so the angle bound is 2° only from W ≈ 32 px on.
#[test]
fn drawn_drone_box_over_all_angles() {
    let mut worst = [0.0f64; 4];
    for &s in &[20.0, 24.5, 31.0, 38.2, 52.0] {
        for k in 0..24 {
            let r = -std::f64::consts::FRAC_PI_2 + 0.013 + k as f64 * std::f64::consts::PI / 24.0;
            for &q in &[0.0, 0.7] {
                let shape = DroneShape::flat(99.8, 100.2, s, r, q);
                let e = box_errors(&shape);
                let angle_tol = if s >= 32.0 { 2.0 } else { 4.5 };
                let ctx = format!("s {s} r {r} q {q}: errors {e:?}");
                assert!(e[0] <= 0.5 && e[1] <= 1.2 && e[2] <= 1.2, "{ctx}");
                assert!(e[3] <= angle_tol, "{ctx}");
                for j in 0..4 {
                    worst[j] = worst[j].max(e[j]);
                }
            }
        }
    }
    eprintln!(
        "worst: centre {:.2} px, sides {:.2}/{:.2} px, angle {:.2} deg",
        worst[0], worst[1], worst[2], worst[3]
    );
}

#[test]
fn drone_shape_parts_follow_the_model() {
    let d = DroneShape::flat(50.0, 40.0, 30.0, 0.0, 0.0);
    assert_eq!(d.short_side(), 10.0);
    // Rotor tips at ±W/2, rotor edge at ±H/2 across, arm between, gaps above the arm.
    assert!(d.contains(50.0 + 14.9, 40.0) && !d.contains(50.0 + 15.1, 40.0));
    assert!(d.contains(50.0 + 10.8, 40.0 + 4.9) && !d.contains(50.0 + 10.8, 40.0 + 5.1));
    assert!(d.contains(50.0 + 6.0, 40.0 + 0.7) && !d.contains(50.0 + 6.0, 40.0 + 1.0));
    assert!(d.contains(50.0, 40.0 + 3.9) && !d.contains(50.0, 40.0 + 4.1));
    // Roll turns the long axis clockwise on screen (towards +v).
    let rolled = DroneShape { roll: 0.5, ..d };
    let (s, c) = 0.5f64.sin_cos();
    assert!(rolled.contains(50.0 + 14.9 * c, 40.0 + 14.9 * s));
    assert!(!rolled.contains(50.0 + 14.9 * c, 40.0 - 14.9 * s));
    let pitched = DroneShape {
        pitch_abs: std::f64::consts::FRAC_PI_2,
        ..d
    };
    assert!((pitched.short_side() - 20.0).abs() < 1e-12);
}

/// The contract with the edge node's inverse: the truth pixel is `FovModel::pixel_from_bearing`
/// of the target's bearing in the TRUE camera frame, built here from the scenario alone.
#[test]
fn projection_matches_fov_model_of_true_pose() {
    let mut sc = scenario("render.toml");
    sc.duration_s = 5.0;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(derive_seed(sc.seed, 1));
    let fine = crate::trajectory::generate(&sc.trajectory, sc.start_time_ns, 5.0, &mut rng);
    for (i, cam) in sc.cameras.iter().enumerate() {
        let plan = plan_camera(&sc, i, 640, 360, 1.0, &[]);
        let model = protocol::geometry::FovModel {
            width_px: 640.0,
            height_px: 360.0,
            fov_x_rad: cam.fov_x_deg.to_radians(),
            fov_y_rad: cam.fov_y_deg.to_radians(),
        };
        let nominal = protocol::geometry::CameraPose::new(
            nalgebra::Vector3::from(cam.position),
            world_from_cam_from_ypr(
                cam.yaw_deg.to_radians(),
                cam.pitch_deg.to_radians(),
                cam.roll_deg.to_radians(),
            ),
        );
        let err = nalgebra::Vector3::from(cam.attitude_error_deg.map(f64::to_radians));
        assert!(
            err.norm() > 0.0,
            "render.toml cameras carry an attitude error"
        );
        let true_pose = nominal.with_attitude_error(&err);
        let mut checked = 0;
        for f in &plan.frames {
            let p = fine.at(f.t_ns).unwrap().p;
            let b = bearing_range(&true_pose.cam_from_world(&p));
            let expect = model.pixel_from_bearing(b.az, b.el).unwrap();
            let (u, v) = f.pixel.unwrap();
            assert!((u - expect.0).abs() < 1e-9 && (v - expect.1).abs() < 1e-9);
            assert!((f.range - b.range).abs() < 1e-9);
            assert!((f.span_px - 640.0 / cam.fov_x_deg.to_radians() / b.range).abs() < 1e-6);
            // The nominal pose differs from the projecting one by the attitude error.
            let nb = bearing_range(&nominal.cam_from_world(&p));
            assert!((nb.az - b.az).abs() + (nb.el - b.el).abs() > 1e-4);
            checked += 1;
        }
        assert_eq!(checked, plan.frames.len());
        assert!(plan.frames.iter().any(|f| f.visible), "camera {}", cam.id);
    }
}

/// The poses and frame times copied from `simulate.rs` agree with `simulate()` frame by frame
/// (fixed cameras and the default scenario's mobile tracking camera), and so does visibility.
#[test]
fn poses_times_and_visibility_match_simulate() {
    for name in ["render.toml", "default.toml"] {
        let mut sc = scenario(name);
        sc.duration_s = 6.0;
        let sim = simulate(&sc, |_| {});
        let mut visible = 0;
        for (i, cam) in sc.cameras.iter().enumerate() {
            // At the scenario's own image size, as the simulation sees it.
            let plan = plan_camera(&sc, i, cam.width_px as u32, cam.height_px as u32, 1.0, &[]);
            let obs: Vec<_> = sim
                .records
                .iter()
                .map(|r| &r.observation)
                .filter(|o| o.camera.as_str() == cam.id)
                .collect();
            assert_eq!(obs.len(), plan.frames.len(), "{name} {}", cam.id);
            for f in &plan.frames {
                let o = obs.iter().find(|o| o.seq.0 == f.frame).unwrap();
                assert_eq!(o.t_capture.ns(), f.t_ns);
                let p: [f64; 3] = f.nominal.position.into();
                assert_eq!(o.cam_position, p, "{name} {} frame {}", cam.id, f.frame);
                assert_eq!(
                    o.world_from_cam,
                    quaternion_to_wxyz(&f.nominal.world_from_cam)
                );
            }
            visible += plan.frames.iter().filter(|f| f.visible).count() as u64;
        }
        assert_eq!(visible, sim.stats.visible, "{name}");
    }
}

#[test]
fn truth_matches_simulate() {
    let mut sc = scenario("render.toml");
    sc.duration_s = 3.0;
    let plan = plan_camera(&sc, 0, 640, 360, 1.0, &[]);
    assert_eq!(plan.truth, simulate(&sc, |_| {}).truth);
}

/// render.toml does what it is for: at 640×360 a 1 m drone spans mostly 16–40 px and stays in
/// view most of the time in every camera.
#[test]
fn render_scenario_keeps_the_drone_in_view_at_useful_sizes() {
    let sc = scenario("render.toml");
    assert_eq!(sc.cameras.len(), 3);
    for (i, cam) in sc.cameras.iter().enumerate() {
        assert_eq!(cam.pointing, crate::scenario::Pointing::Fixed);
        assert_eq!(cam.frame_rate_hz, 30.0);
        let plan = plan_camera(&sc, i, 640, 360, 1.0, &[]);
        let n = plan.frames.len() as f64;
        let mut spans: Vec<f64> = plan
            .frames
            .iter()
            .filter(|f| f.visible)
            .map(|f| f.span_px)
            .collect();
        spans.sort_by(f64::total_cmp);
        let visible = spans.len() as f64 / n;
        let in_band = spans.iter().filter(|s| (16.0..=40.0).contains(*s)).count() as f64
            / spans.len().max(1) as f64;
        eprintln!(
            "{}: visible {:.1}% span p5 {:.1} p50 {:.1} p95 {:.1} in 16..40 {:.1}%",
            cam.id,
            100.0 * visible,
            quantile(&spans, 0.05),
            quantile(&spans, 0.5),
            quantile(&spans, 0.95),
            100.0 * in_band
        );
        assert!(visible >= 0.75, "{}: visible {visible}", cam.id);
        assert!(in_band >= 0.75, "{}: in band {in_band}", cam.id);
    }
    let max_acc = plan_camera(&sc, 0, 640, 360, 1.0, &[])
        .truth
        .samples()
        .iter()
        .map(|s| s.a[0].hypot(s.a[1]))
        .fold(0.0, f64::max);
    assert!(max_acc > 4.5, "maneuvers are kept: {max_acc}");
}

/// The pixel noise is zero-mean Gaussian with σ = NOISE_SIGMA and independent between pixels
/// and frames.
#[test]
fn pixel_noise_is_gaussian_with_the_given_sigma() {
    let c = Canvas::new(200, 100, [128.0; 3]);
    let frame = |seed: u64| {
        let m = c
            .to_mat_with_noise(NOISE_SIGMA, &mut NoiseRng::new(seed))
            .unwrap();
        m.data_bytes()
            .unwrap()
            .iter()
            .map(|b| f64::from(*b) - 128.0)
            .collect::<Vec<_>>()
    };
    let (a, b) = (frame(1), frame(2));
    let n = a.len() as f64;
    let mean = a.iter().sum::<f64>() / n;
    let var = a.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / n;
    // Quantisation to integers adds 1/12 to the variance.
    let sigma = (var - 1.0 / 12.0).sqrt();
    assert!(mean.abs() < 0.05, "mean {mean}");
    assert!(
        (sigma - f64::from(NOISE_SIGMA)).abs() < 0.05,
        "sigma {sigma}"
    );
    // Rounded values within ±σ: |σ·z| < σ + 0.5, i.e. |z| < 1.25: probability 0.7887.
    let within = a.iter().filter(|x| x.abs() <= 2.0).count() as f64 / n;
    assert!((within - 0.7887).abs() < 0.01, "P(|x| <= σ) {within}");
    let corr = |x: &[f64], y: &[f64]| x.iter().zip(y).map(|(p, q)| p * q).sum::<f64>() / n / var;
    assert!(corr(&a, &b).abs() < 0.02, "frames independent");
    assert!(
        corr(&a[..a.len() - 1], &a[1..]).abs() < 0.02,
        "neighbours independent"
    );
}

#[test]
fn frames_are_deterministic_and_seeded() {
    let sc = scenario("render.toml");
    let plan = plan_camera(&sc, 1, 160, 90, 1.0, &[]);
    let checksum = |seed: u64| {
        let scene = Scene::new(160, 90, seed).unwrap();
        plan.frames[..5]
            .iter()
            .map(|f| {
                let m = scene
                    .frame(f.frame, f.t_rel, drone_shape(f).as_ref())
                    .unwrap();
                fnv1a(m.data_bytes().unwrap())
            })
            .collect::<Vec<_>>()
    };
    let a = checksum(scene_seed(&sc, 1));
    assert_eq!(a, checksum(scene_seed(&sc, 1)));
    assert_ne!(a, checksum(scene_seed(&sc, 2)));
    // Frames differ from each other (noise, motion).
    assert_ne!(a[0], a[1]);
}

struct Blob {
    centroid: (f64, f64),
    mass: f64,
}

/// Dark connected regions of a frame, by darkness mass (largest first).
fn dark_blobs(frame: &Mat) -> Vec<Blob> {
    let level = 100.0;
    let g = grey(frame);
    let mask = dark_mask(frame, level);
    let (mut labels, mut stats, mut centroids) = (Mat::default(), Mat::default(), Mat::default());
    let n = imgproc::connected_components_with_stats(
        &mask,
        &mut labels,
        &mut stats,
        &mut centroids,
        8,
        opencv::core::CV_32S,
    )
    .unwrap();
    let mut mass = vec![0.0; n as usize];
    let lab = labels.data_typed::<i32>().unwrap();
    for (l, v) in lab.iter().zip(g.data_bytes().unwrap()) {
        if *l > 0 {
            mass[*l as usize] += level - f64::from(*v);
        }
    }
    let mut blobs: Vec<Blob> = (1..n)
        .map(|l| Blob {
            centroid: (
                *centroids.at_2d::<f64>(l, 0).unwrap(),
                *centroids.at_2d::<f64>(l, 1).unwrap(),
            ),
            mass: mass[l as usize],
        })
        .collect();
    blobs.sort_by(|a, b| b.mass.total_cmp(&a.mass));
    blobs
}

struct TruthRow {
    visible: bool,
    occluded: bool,
    centre: Option<(f64, f64)>,
    span: f64,
}

fn read_truth_rows(path: &Path) -> Vec<TruthRow> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some(FRAME_TRUTH_HEADER));
    lines
        .map(|l| {
            let c: Vec<&str> = l.split(',').collect();
            assert_eq!(c.len(), 13, "{l}");
            let num = |i: usize| c[i].parse::<f64>().ok();
            TruthRow {
                visible: c[2] == "1",
                occluded: c[12] == "1",
                centre: num(3).zip(num(4)),
                span: num(5).unwrap(),
            }
        })
        .collect()
}

#[test]
fn end_to_end_small_render() {
    let mut sc = scenario("render.toml");
    sc.duration_s = 1.0;
    let camera = sc.cameras[0].id.clone();
    let dirs = [temp_dir("a"), temp_dir("b")];
    let occlusion: Occlusion = "0.61:0.79".parse().unwrap();
    let mut reports = Vec::new();
    for dir in &dirs {
        let opts = RenderOptions {
            camera: camera.clone(),
            out: dir.clone(),
            width: 320,
            height: 180,
            span_m: 1.0,
            occlusions: vec![occlusion],
            show_progress: false,
        };
        reports.push(render(&sc, &opts).unwrap());
    }
    let dir = &dirs[0];
    let names = [
        format!("{camera}.avi"),
        format!("{camera}-truth.csv"),
        format!("{camera}-camera.json"),
        format!("{camera}-pose.csv"),
        "truth.csv".to_string(),
    ];
    for name in &names {
        let a = std::fs::read(dir.join(name)).unwrap();
        assert!(!a.is_empty(), "{name}");
        // Same inputs, same bytes (video included).
        assert_eq!(a, std::fs::read(dirs[1].join(name)).unwrap(), "{name}");
    }
    let frames = reports[0].frames;
    assert_eq!(frames, 31, "t = 0, 1/30, ..., 1 s");

    let rows = read_truth_rows(&dir.join(format!("{camera}-truth.csv")));
    assert_eq!(rows.len() as u64, frames);
    let poses = std::fs::read_to_string(dir.join(format!("{camera}-pose.csv"))).unwrap();
    assert_eq!(poses.lines().next(), Some(POSE_HEADER));
    assert_eq!(poses.lines().count() as u64, frames + 1);
    let json: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.join(format!("{camera}-camera.json"))).unwrap(),
    )
    .unwrap();
    assert_eq!(json["camera"], camera.as_str());
    assert_eq!(json["width"], 320);
    assert_eq!(json["fps"], 30.0);
    assert_eq!(json["model"]["fov"]["fov_x_deg"], sc.cameras[0].fov_x_deg);
    let wxyz = quaternion_to_wxyz(&world_from_cam_from_ypr(
        sc.cameras[0].yaw_deg.to_radians(),
        sc.cameras[0].pitch_deg.to_radians(),
        sc.cameras[0].roll_deg.to_radians(),
    ));
    let got: Vec<f64> = json["world_from_cam_wxyz"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert_eq!(got, wxyz.to_vec(), "the NOMINAL pose");
    let truth = protocol::files::read_truth(&dir.join("truth.csv")).unwrap();
    assert_eq!(truth.len(), 201);

    let mut cap = VideoCapture::from_file(dir.join(&names[0]).to_str().unwrap(), CAP_ANY).unwrap();
    assert!(cap.is_opened().unwrap());
    assert_eq!(cap.get(CAP_PROP_FRAME_COUNT).unwrap() as u64, frames);
    let (mut matched, mut visible, mut read) = (0, 0, 0);
    let mut frame = Mat::default();
    while cap.read(&mut frame).unwrap() {
        assert_eq!((frame.cols(), frame.rows()), (320, 180));
        let row = &rows[read];
        read += 1;
        let blobs = dark_blobs(&frame);
        let near =
            |b: &Blob, (cx, cy): (f64, f64)| (b.centroid.0 - cx).hypot(b.centroid.1 - cy) < 1.5;
        if row.visible {
            visible += 1;
            let c = row.centre.unwrap();
            assert!(row.span > 4.0);
            matched += usize::from(blobs.first().is_some_and(|b| near(b, c)));
        }
        if row.occluded {
            assert!(!row.visible);
            let c = row.centre.unwrap();
            assert!(
                !blobs.iter().any(|b| near(b, c)),
                "occluded drone not drawn"
            );
        }
    }
    assert_eq!(read as u64, frames);
    assert_eq!(rows.iter().filter(|r| r.occluded).count(), 5);
    assert!(visible >= 20, "visible {visible}");
    assert!(
        matched as f64 >= 0.9 * visible as f64,
        "darkest blob at the drone in {matched} of {visible} visible frames"
    );
    for d in &dirs {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn unknown_camera_and_bad_options_are_errors() {
    let sc = scenario("render.toml");
    let opts = RenderOptions {
        camera: "nope".into(),
        out: temp_dir("bad"),
        width: 640,
        height: 360,
        span_m: 1.0,
        occlusions: vec![],
        show_progress: false,
    };
    let e = render(&sc, &opts).unwrap_err().to_string();
    assert!(e.contains("nope") && e.contains(&sc.cameras[0].id), "{e}");
    let e = render(
        &sc,
        &RenderOptions {
            camera: sc.cameras[0].id.clone(),
            width: 8,
            ..opts.clone()
        },
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("width"), "{e}");
    // A folder where the video should go: the writer cannot open, and says so.
    let blocked = temp_dir("blocked");
    std::fs::create_dir_all(blocked.join(format!("{}.avi", sc.cameras[0].id))).unwrap();
    let mut short = sc.clone();
    short.duration_s = 0.1;
    let e = render(
        &short,
        &RenderOptions {
            camera: sc.cameras[0].id.clone(),
            out: blocked.clone(),
            ..opts.clone()
        },
    )
    .unwrap_err();
    assert!(matches!(e, RenderError::WriterNotOpened { .. }), "{e}");
    let _ = std::fs::remove_dir_all(&opts.out);
    let _ = std::fs::remove_dir_all(&blocked);
}

/// The attitude logs carry the tilt the renderer draws: the UAV's up axis, taken from the log
/// at a frame's time (interpolated between samples that straddle it) into the true camera
/// frame, gives the frame's image roll and pitch.
#[test]
fn attitude_logs_reproduce_the_drawn_tilt_between_samples() {
    let mut sc = scenario("render.toml");
    sc.duration_s = 6.0;
    let plan = plan_camera(&sc, 0, 640, 360, 1.0, &[]);
    let imu = &plan.imu;
    let step = imu[1].t_ns - imu[0].t_ns;
    assert_eq!(step, 10_000_000);
    assert!(imu[0].t_ns < plan.frames[0].t_ns);
    assert!(imu.last().unwrap().t_ns > plan.frames.last().unwrap().t_ns);
    let mut worst: f64 = 0.0;
    for f in plan.frames.iter().filter(|f| f.in_front) {
        let k = imu.partition_point(|s| s.t_ns <= f.t_ns);
        let (a, b) = (&imu[k - 1], &imu[k]);
        assert!(
            a.t_ns != f.t_ns && b.t_ns != f.t_ns,
            "samples are offset from frames"
        );
        let s = (f.t_ns - a.t_ns) as f64 / (b.t_ns - a.t_ns) as f64;
        let uav = a.world_from_uav.slerp(&b.world_from_uav, s);
        let n_cam =
            f.true_pose.world_from_cam.inverse() * (uav * nalgebra::Vector3::new(0.0, 0.0, -1.0));
        let t = protocol::tilt::image_tilt(&n_cam, &f.p_cam);
        let droll = protocol::angle::wrap_half_pi(t.roll - f.roll).abs();
        worst = worst.max(droll).max((t.pitch - f.pitch).abs());
    }
    assert!(
        worst.to_degrees() < 0.5,
        "worst tilt difference {}°",
        worst.to_degrees()
    );
}

/// Both attitude logs are written next to the video, one row per sample, with the authors'
/// UAV quaternion in x/y-swapped axes.
#[test]
fn render_writes_both_attitude_logs() {
    let mut sc = scenario("render.toml");
    sc.duration_s = 1.0;
    let dir = temp_dir("imu");
    let report = render(
        &sc,
        &RenderOptions {
            camera: "cam2".into(),
            out: dir.clone(),
            width: 160,
            height: 90,
            span_m: 1.0,
            occlusions: vec![],
            show_progress: false,
        },
    )
    .unwrap();
    let generic = std::fs::read_to_string(dir.join("cam2-imu.csv")).unwrap();
    let authors = std::fs::read_to_string(dir.join("Msg_cam2.csv")).unwrap();
    assert!(report.files.contains(&dir.join("Msg_cam2.csv")));
    let g: Vec<&str> = generic.lines().collect();
    let a: Vec<&str> = authors.lines().collect();
    assert_eq!(g[0], imu::GENERIC_HEADER);
    assert_eq!(a[0], imu::AUTHORS_HEADER);
    assert_eq!(g.len(), a.len());
    assert!(g.len() > 90, "{} rows", g.len());
    let num = |row: &str, i: usize| row.split(',').nth(i).unwrap().parse::<f64>().unwrap();
    let q = nalgebra::UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(
        num(g[5], 5),
        num(g[5], 6),
        num(g[5], 7),
        num(g[5], 8),
    ));
    let r = nalgebra::UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(
        num(a[5], 13),
        num(a[5], 10),
        num(a[5], 11),
        num(a[5], 12),
    ));
    assert!(imu::swap_xy(&r).angle_to(&q) < 1e-9);
    // The logged attitudes are the plan's, turned by the IMU noise.
    let plan = plan_camera(&sc, 1, 160, 90, 1.0, &[]);
    let exact = plan.imu[4].world_from_uav;
    let err = exact.angle_to(&q).to_degrees();
    assert!(err > 0.0 && err < 6.0 * imu::UAV_NOISE_DEG, "{err}°");
    // time_s counts from frame 0, the first sample is 7 ms before it.
    assert!((num(a[1], 0) + 0.007).abs() < 1e-9);
}

/// The pinhole lens of `render-pinhole.toml`: the truth pixel is OpenCV's documented pinhole +
/// Brown–Conrady forward model (written out here) of the target's direction in the true camera
/// frame, and the lens's local map turns a level segment at (az, el) by
/// `atan(tan el · sin az)` plus the distortion's turn (a few degrees there, not zero).
#[test]
fn pinhole_render_projects_through_opencvs_model_and_turns_level_boxes_off_axis() {
    let sc = scenario("render-pinhole.toml");
    let plan = plan_camera(&sc, 0, 640, 360, 1.0, &[]);
    let protocol::geometry::Lens::Pinhole {
        model,
        distortion: Some(d),
    } = plan.lens
    else {
        panic!(
            "render-pinhole.toml renders a distorted pinhole: {:?}",
            plan.lens
        );
    };
    let f = 320.0 / 35f64.to_radians().tan();
    assert!((model.fx - f).abs() < 1e-9 && (model.fy - f).abs() < 1e-9);
    let [k1, k2, p1, p2, k3] = d.k;
    let mut checked = 0;
    let mut turns = Vec::new();
    for fr in plan.frames.iter().filter(|f| f.visible) {
        let p = fr.p_cam;
        let (x, y) = (p.y / p.x, p.z / p.x);
        let r2 = x * x + y * y;
        let radial = 1.0 + k1 * r2 + k2 * r2 * r2 + k3 * r2 * r2 * r2;
        let xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
        let yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
        let (u, v) = fr.pixel.unwrap();
        assert!((u - (f * xd + 320.0)).abs() < 1e-6 && (v - (f * yd + 180.0)).abs() < 1e-6);
        // Without the distortion the image of the plane's x axis (a level segment) is turned
        // by the pinhole's atan(tan el · sin az).
        let ideal = protocol::geometry::Lens::Pinhole {
            model,
            distortion: None,
        };
        let m = pixel_from_plane(&ideal, &p).unwrap();
        let turn = m[(1, 0)].atan2(m[(0, 0)]);
        let pinhole_turn = (fr.el.tan() * fr.az.sin()).atan();
        assert!(
            (turn - pinhole_turn).abs() < 1e-6,
            "{turn} vs {pinhole_turn}"
        );
        // With it, the largest turn of any segment direction (the map's departure from a
        // similarity, which is what a raw pixel angle would carry into the roll).
        let m = fr.pixel_from_plane;
        let worst = (0..36)
            .map(|k| {
                let a = k as f64 * std::f64::consts::PI / 36.0;
                let img = m * nalgebra::Vector2::new(a.cos(), a.sin());
                protocol::angle::wrap_half_pi(img.y.atan2(img.x) - a).abs()
            })
            .fold(0.0, f64::max);
        turns.push(worst.to_degrees());
        checked += 1;
    }
    assert!(checked > 100, "{checked} visible frames");
    turns.sort_by(f64::total_cmp);
    let median = turns[turns.len() / 2];
    println!(
        "largest turn of a segment by the lens: median {median:.2}°, up to {:.2}°",
        turns[turns.len() - 1]
    );
    assert!(
        median > 2.0,
        "the drone is imaged off axis: median turn {median:.2}°"
    );
    // On the axis of the FOV-linear lens the local map is the identity.
    let fov = protocol::geometry::Lens::Fov(protocol::geometry::FovModel {
        width_px: 640.0,
        height_px: 360.0,
        fov_x_rad: 34f64.to_radians(),
        fov_y_rad: 19.125f64.to_radians(),
    });
    let m = pixel_from_plane(&fov, &nalgebra::Vector3::new(30.0, 0.0, 0.0)).unwrap();
    assert!((m - nalgebra::Matrix2::identity()).norm() < 1e-6, "{m}");
}
