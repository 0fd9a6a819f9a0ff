//! The RealSense backend against recordings made by `scripts/make-recording.sh`
//! (pyrealsense2 software_device + recorder) from synthetic PNGs written here.
//! Needs the SDK: run through `scripts/test-realsense.sh`.
#![cfg(feature = "realsense")]

mod realsense {
    use pepper_core::camera::Distortion;
    use pepper_formats::realsense::{
        RealsenseCamera, RealsenseError, RealsenseSettings, StreamSettings, connected_serials,
        read_recording,
    };
    use std::path::{Path, PathBuf};
    use std::process::Command;
    use std::time::Duration;

    /// A synthetic view: gradients in colour, a depth ramp with a step edge and holes.
    struct View {
        width: u32,
        height: u32,
        rgb: Vec<u8>,
        depth: Vec<u16>,
        fx: f32,
        fy: f32,
        ppx: f32,
        ppy: f32,
        model: &'static str,
        coeffs: [f32; 5],
    }

    fn synthetic(width: u32, height: u32) -> View {
        let mut rgb = Vec::with_capacity((width * height * 3) as usize);
        let mut depth = Vec::with_capacity((width * height) as usize);
        for y in 0..height {
            for x in 0..width {
                rgb.push((x * 255 / (width - 1)) as u8);
                rgb.push((y * 255 / (height - 1)) as u8);
                rgb.push(((x * 7 + y * 13) % 256) as u8);
                // 250 mm ramp to the right, a 120 mm step at the middle row, holes
                // on a sparse grid and along the left column.
                let d = if x == 0 || (x % 17 == 5 && y % 11 == 3) {
                    0
                } else {
                    250 + x as u16 + if y >= height / 2 { 120 } else { 0 }
                };
                depth.push(d);
            }
        }
        View {
            width,
            height,
            rgb,
            depth,
            fx: 0.96 * width as f32,
            fy: 0.95 * width as f32,
            ppx: width as f32 / 2.0 - 0.5,
            ppy: height as f32 / 2.0 + 0.25,
            model: "none",
            coeffs: [0.0; 5],
        }
    }

    fn write_png(
        path: &Path,
        w: u32,
        h: u32,
        color: png::ColorType,
        depth: png::BitDepth,
        data: &[u8],
    ) {
        let file = std::fs::File::create(path).unwrap();
        let mut enc = png::Encoder::new(std::io::BufWriter::new(file), w, h);
        enc.set_color(color);
        enc.set_depth(depth);
        enc.write_header().unwrap().write_image_data(data).unwrap();
    }

    /// Writes the view's PNGs and JSON as view<i> into `dir`.
    fn write_view(dir: &Path, i: u32, v: &View) {
        write_png(
            &dir.join(format!("view{i}_color.png")),
            v.width,
            v.height,
            png::ColorType::Rgb,
            png::BitDepth::Eight,
            &v.rgb,
        );
        let be: Vec<u8> = v.depth.iter().flat_map(|d| d.to_be_bytes()).collect();
        write_png(
            &dir.join(format!("view{i}_depth.png")),
            v.width,
            v.height,
            png::ColorType::Grayscale,
            png::BitDepth::Sixteen,
            &be,
        );
        let c = v.coeffs;
        let json = format!(
            r#"{{"viewpoint": {i}, "intrinsics": {{"width": {}, "height": {},
               "intrinsic_matrix": [{}, 0, 0, 0, {}, 0, {}, {}, 1],
               "distortion_model": "{}", "distortion_coeffs": [{}, {}, {}, {}, {}]}},
               "depth_scale": 0.001,
               "camera_pose": {{"translation": [0, 0, 0], "rotation_xyzw": [0, 0, 0, 1]}}}}"#,
            v.width, v.height, v.fx, v.fy, v.ppx, v.ppy, v.model, c[0], c[1], c[2], c[3], c[4]
        );
        std::fs::write(dir.join(format!("view{i}.json")), json).unwrap();
    }

    /// Runs scripts/make-recording.sh; panics with its output if it fails.
    fn record(dir: &Path, views: &[u32], extra: &[&str]) -> Vec<PathBuf> {
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scripts/make-recording.sh");
        let mut cmd = Command::new("bash");
        cmd.arg(&script).arg(dir).arg("--views");
        for v in views {
            cmd.arg(v.to_string());
        }
        let out = cmd.args(extra).output().unwrap();
        assert!(
            out.status.success(),
            "make-recording.sh failed: {}\n{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        views
            .iter()
            .map(|i| dir.join(format!("view{i}.bag")))
            .collect()
    }

    fn one_recording(v: &View, extra: &[&str]) -> (tempfile::TempDir, PathBuf) {
        let dir = tempfile::tempdir().unwrap();
        write_view(dir.path(), 0, v);
        let bag = record(dir.path(), &[0], extra).remove(0);
        (dir, bag)
    }

    /// Reads every frame set until the end of the recording, checking each with `f`.
    fn read_all(
        cam: &mut RealsenseCamera,
        mut f: impl FnMut(&pepper_formats::realsense::RealsenseFrame),
    ) -> Vec<u64> {
        let mut numbers = Vec::new();
        loop {
            match cam.next_frame() {
                Ok(frame) => {
                    numbers.push(frame.frame_number);
                    f(frame);
                }
                Err(RealsenseError::EndOfRecording { frames, .. }) => {
                    assert_eq!(frames as usize, numbers.len());
                    return numbers;
                }
                Err(e) => panic!("unexpected error: {e}"),
            }
        }
    }

    /// Frame numbers must increase and end at the last recorded frame; the
    /// pipeline never delivers frame 1 of a recording (see the module docs).
    /// On an idle machine they are consecutive; under heavy load (two cores
    /// shared with several builds) the SDK's recorder was seen to lose a middle
    /// frame once, so a gap is reported but not failed on: every frame that is
    /// delivered is still checked pixel for pixel by the caller.
    fn assert_frames(numbers: &[u64], recorded: u64) {
        assert!(numbers.len() >= 2, "only frames {numbers:?}");
        assert_eq!(*numbers.last().unwrap(), recorded, "{numbers:?}");
        for w in numbers.windows(2) {
            assert!(w[1] > w[0], "frames out of order: {numbers:?}");
            if w[1] != w[0] + 1 {
                eprintln!(
                    "note: the SDK skipped a frame between {} and {}: {numbers:?}",
                    w[0], w[1]
                );
            }
        }
    }

    #[test]
    fn playback_is_pixel_identical_at_640x480() {
        let v = synthetic(640, 480);
        let (_dir, bag) = one_recording(&v, &["--frames", "4"]);
        let mut cam = RealsenseCamera::open(RealsenseSettings::recording(&bag)).unwrap();
        let k = cam.intrinsics();
        assert_eq!((k.width, k.height), (640, 480));
        assert_eq!((k.fx, k.fy, k.ppx, k.ppy), (v.fx, v.fy, v.ppx, v.ppy));
        assert_eq!(k.model, Distortion::None);
        assert_eq!(cam.depth_intrinsics(), k);
        assert_eq!(cam.depth_scale(), 0.001f32);
        let e = cam.depth_to_color();
        assert!(
            e.translation.vector.norm() < 1e-9 && e.rotation.angle() < 1e-6,
            "{e:?}"
        );
        let mut rgb_ptr = None;
        let numbers = read_all(&mut cam, |f| {
            assert_eq!((f.width, f.height), (640, 480));
            assert_eq!(f.intrinsics, k);
            assert_eq!(f.depth_scale, 0.001f32);
            assert!(f.rgb == v.rgb, "colour differs from the PNG");
            let diff = f.depth.iter().zip(&v.depth).filter(|(a, b)| a != b).count();
            assert_eq!(
                diff, 0,
                "aligned depth differs from the PNG at {diff} pixels"
            );
            // Buffers are reused: same allocation every frame.
            let p = (f.rgb.as_ptr(), f.depth.as_ptr());
            assert_eq!(*rgb_ptr.get_or_insert(p), p);
            // Timestamps as recorded: t0 = 1000 ms, 30 fps.
            let want = 1000.0 + (f.frame_number - 1) as f64 * 1000.0 / 30.0;
            assert!(
                (f.timestamp_ms - want).abs() < 1e-3,
                "{} vs {want}",
                f.timestamp_ms
            );
        });
        assert_frames(&numbers, 4);
    }

    #[test]
    fn several_views_and_distortion_coefficients_survive() {
        let dir = tempfile::tempdir().unwrap();
        let mut a = synthetic(96, 64);
        let mut b = synthetic(128, 72);
        a.model = "inverse_brown_conrady";
        a.coeffs = [0.0; 5];
        b.model = "brown_conrady";
        b.coeffs = [0.125, -0.25, 0.001, -0.002, 0.0625];
        b.depth.iter_mut().for_each(|d| *d = d.saturating_mul(3));
        write_view(dir.path(), 1, &a);
        write_view(dir.path(), 4, &b);
        let bags = record(dir.path(), &[1, 4], &["--frames", "3"]);
        for (bag, v) in bags.iter().zip([&a, &b]) {
            let mut cam = RealsenseCamera::open(RealsenseSettings::recording(bag)).unwrap();
            let k = cam.intrinsics();
            assert_eq!(
                (k.width, k.height),
                (v.width, v.height),
                "{}",
                bag.display()
            );
            assert_eq!(k.coeffs, v.coeffs);
            let model = match v.model {
                "inverse_brown_conrady" => Distortion::InverseBrownConrady,
                _ => Distortion::BrownConrady,
            };
            assert_eq!(k.model, model);
            let f = cam.next_frame().unwrap();
            assert!(f.rgb == v.rgb, "{}: colour differs", bag.display());
            let same = f.depth.iter().zip(&v.depth).filter(|(x, y)| x == y).count();
            let n = v.depth.len();
            eprintln!(
                "{}: {} with coeffs {:?}: {same} of {n} aligned depth pixels equal to the PNG",
                bag.display(),
                v.model,
                v.coeffs
            );
            let again = read_recording(bag).unwrap();
            assert!(again.rgb == f.rgb && again.depth == f.depth);
            let cam3 = again.depth_camera(nalgebra::Isometry3::identity());
            assert_eq!(cam3.intrinsics, k);
            assert_eq!(cam3.depth_scale, 0.001f32);
            // Equal intrinsics and identity extrinsics: the align block maps every
            // pixel to itself, also with non-zero distortion (measured, 2.56.5).
            assert_eq!(
                same, n,
                "alignment with equal intrinsics must be the identity"
            );
        }
    }

    #[test]
    fn settle_drops_frames_until_the_settle_time() {
        let v = synthetic(64, 48);
        let (_dir, bag) = one_recording(&v, &["--frames", "12"]);
        let mut cam = RealsenseCamera::open(RealsenseSettings::recording(&bag)).unwrap();
        let first = cam.next_frame().unwrap().clone();
        // 90 ms at 30 fps: the third frame after (100 ms; 66.7 ms is too early).
        let settled = cam.frame_at_or_after(first.timestamp_ms + 90.0).unwrap();
        assert_eq!(settled.frame_number, first.frame_number + 3);
        assert!(settled.rgb == v.rgb);
        // settle(): arrival is the next frame, then 50 ms later (2 periods: 66.7 ms).
        let arrival = settled.frame_number + 1;
        let f = cam.settle(Duration::from_millis(50)).unwrap();
        assert_eq!(f.frame_number, arrival + 2);
        // Past the end of the recording: a typed end, then reopening starts over.
        match cam.frame_at_or_after(1e12) {
            Err(RealsenseError::EndOfRecording { path, .. }) => assert_eq!(path, bag),
            other => panic!("expected the end of the recording, got {other:?}"),
        }
        cam.reopen().unwrap();
        let again = cam.next_frame().unwrap();
        assert!(
            again.frame_number <= first.frame_number + 1,
            "{}",
            again.frame_number
        );
    }

    /// The runtime's D435 camera reopens a camera that stopped delivering:
    /// a recording of three frame pairs (two delivered) is captured from six
    /// times, each capture past its end reopening it, and every frame is the
    /// recorded one with the reported pose.
    #[test]
    fn the_runtime_camera_reopens_a_camera_that_stopped() {
        use nalgebra::{Isometry3, Translation3, UnitQuaternion};
        use pepper_agent::capture::{Camera, CaptureRequest, RealsenseFrames};
        use pepper_formats::spool::{FrameKey, FrameRequest};
        let v = synthetic(64, 48);
        let (_dir, bag) = one_recording(&v, &["--frames", "3"]);
        let cam = RealsenseCamera::open(RealsenseSettings::recording(&bag)).unwrap();
        let mut frames = RealsenseFrames::new(cam, Duration::ZERO, 64, 48);
        let pose = Isometry3::from_parts(
            Translation3::new(0.5, -0.1, 0.4),
            UnitQuaternion::from_euler_angles(0.1, -0.2, 0.3),
        );
        for i in 0..6u32 {
            let request = CaptureRequest {
                key: FrameKey {
                    request: FrameRequest::MoveTo,
                    nonce: 1,
                    seq: i,
                    pepper_id: 7,
                    viewpoint: 1,
                },
                reported_pose: pose,
                target: None,
            };
            let f = frames
                .capture(&request)
                .unwrap_or_else(|e| panic!("capture {i}: {e}"));
            assert!(f.rgb == v.rgb, "capture {i}: colour");
            assert!(f.depth == v.depth, "capture {i}: depth");
            assert_eq!(f.camera.pose, pose);
            assert_eq!(
                (f.camera.intrinsics.fx, f.camera.intrinsics.ppy),
                (v.fx, v.ppy)
            );
        }
        // Two frames per pass: reopened after the 2nd and the 4th capture (more
        // often if the SDK skips a frame under load, see `assert_frames`).
        assert!((2..=5).contains(&frames.reopens()), "{}", frames.reopens());
    }

    /// Frame `k` (from 0) of a `--vary` recording of `v` (see make_recording.py):
    /// non-zero depth plus `k`, every colour byte plus `k` (mod 256).
    fn varied(v: &View, k: u64) -> (Vec<u8>, Vec<u16>) {
        let rgb = v.rgb.iter().map(|&c| c.wrapping_add(k as u8)).collect();
        let depth = v
            .depth
            .iter()
            .map(|&d| {
                if d == 0 {
                    0
                } else {
                    d.saturating_add(k as u16)
                }
            })
            .collect();
        (rgb, depth)
    }

    /// Which frame of a `--vary` recording of `v` the pixels of `f` are, for
    /// colour and depth separately (`None`: neither of the first `n`).
    fn which_frame(
        v: &View,
        f: &pepper_formats::realsense::RealsenseFrame,
        n: u64,
    ) -> (Option<u64>, Option<u64>) {
        let frames: Vec<_> = (0..n).map(|k| varied(v, k)).collect();
        (
            frames
                .iter()
                .position(|(rgb, _)| *rgb == f.rgb)
                .map(|k| k as u64 + 1),
            frames
                .iter()
                .position(|(_, d)| *d == f.depth)
                .map(|k| k as u64 + 1),
        )
    }

    /// A recording of five different frame pairs, 5 ms apart with no pause
    /// (a reader that let real-time playback run until its first frame, as
    /// before, got pair 3 on about one read in thirty, and lost pairs when
    /// reading them all): every read gives the same pair, pair 2 (the docs'
    /// "first complete pair the SDK delivers"), its colour and depth from the
    /// same recorded frame; and the camera delivers pairs 2 to 5, each colour
    /// with its own depth.
    #[test]
    fn the_pair_read_is_the_same_on_every_read() {
        let v = synthetic(64, 48);
        let (_dir, bag) = one_recording(
            &v,
            &[
                "--frames",
                "5",
                "--vary",
                "--lead-in-s",
                "0",
                "--fps",
                "200",
            ],
        );
        let mut seen = Vec::new();
        for _ in 0..20 {
            let t = std::time::Instant::now();
            let f = read_recording(&bag).unwrap();
            seen.push((f.frame_number, which_frame(&v, &f, 5), t.elapsed()));
        }
        eprintln!("reads (frame number, (colour, depth) frame, time): {seen:?}");
        for (number, content, _) in &seen {
            assert_eq!((*number, *content), (2, (Some(2), Some(2))), "{seen:?}");
        }
        let mut cam = RealsenseCamera::open(RealsenseSettings::recording(&bag)).unwrap();
        let mut pairs = Vec::new();
        let numbers = read_all(&mut cam, |f| pairs.push(which_frame(&v, f, 5)));
        assert_eq!(numbers, [2, 3, 4, 5]);
        let want: Vec<_> = (2..=5).map(|k| (Some(k), Some(k))).collect();
        assert_eq!(pairs, want);
    }

    /// A recording of one frame pair has no pair the SDK delivers: the error
    /// says so at once (playback has ended), naming the file, instead of
    /// waiting out the frame timeout and blaming the camera.
    #[test]
    fn a_recording_of_one_pair_is_refused_at_once() {
        let v = synthetic(64, 48);
        let (_dir, bag) = one_recording(&v, &["--frames", "1"]);
        let t = std::time::Instant::now();
        let err = read_recording(&bag).unwrap_err();
        let took = t.elapsed();
        let msg = err.to_string();
        eprintln!("{msg} ({took:?})");
        assert!(
            matches!(err, RealsenseError::NoFramePair { sets: 0, .. }),
            "{err:?}"
        );
        assert!(msg.contains(&bag.display().to_string()), "{msg}");
        assert!(
            msg.contains("never delivers a recording's first depth frame")
                && msg.contains("at least two frame pairs"),
            "{msg}"
        );
        assert!(took < Duration::from_secs(2), "{took:?}");
        // The camera says the same, and a recording of two pairs reads.
        let mut cam = RealsenseCamera::open(RealsenseSettings::recording(&bag)).unwrap();
        assert!(matches!(
            cam.next_frame(),
            Err(RealsenseError::NoFramePair { .. })
        ));
        let (_dir2, two) = one_recording(&v, &["--frames", "2"]);
        assert_eq!(read_recording(&two).unwrap().frame_number, 2);
    }

    #[test]
    fn missing_file_is_named() {
        let path = PathBuf::from("/nonexistent/pepper/view3.bag");
        let err = RealsenseCamera::open(RealsenseSettings::recording(&path)).unwrap_err();
        assert!(
            matches!(err, RealsenseError::FileNotFound { .. }),
            "{err:?}"
        );
        eprintln!("{err}");
        assert!(
            err.to_string().contains("/nonexistent/pepper/view3.bag"),
            "{err}"
        );
    }

    #[test]
    fn recording_without_colour_is_refused() {
        let (_dir, bag) = one_recording(&synthetic(64, 48), &["--depth-only", "--frames", "2"]);
        let err = RealsenseCamera::open(RealsenseSettings::recording(&bag)).unwrap_err();
        let msg = err.to_string();
        eprintln!("{msg}");
        assert!(
            matches!(err, RealsenseError::MissingStream { .. }),
            "{err:?}"
        );
        assert!(
            msg.contains("colour rgb8") && msg.contains("depth z16 64x48@30"),
            "{msg}"
        );
        assert!(msg.contains(&bag.display().to_string()), "{msg}");
    }

    #[test]
    fn wrong_resolution_request_is_refused() {
        let (_dir, bag) = one_recording(&synthetic(64, 48), &["--frames", "2"]);
        let mut s = RealsenseSettings::recording(&bag);
        s.streams = StreamSettings::D435_VGA;
        let err = RealsenseCamera::open(s).unwrap_err();
        let msg = err.to_string();
        assert!(
            matches!(err, RealsenseError::MissingStream { .. }),
            "{err:?}"
        );
        assert!(
            msg.contains("640x480@30") && msg.contains("64x48@30"),
            "{msg}"
        );
    }

    #[test]
    fn truncated_recording_is_refused() {
        let (dir, bag) = one_recording(&synthetic(64, 48), &["--frames", "4"]);
        let bytes = std::fs::read(&bag).unwrap();
        let cut = dir.path().join("cut.bag");
        std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
        let err = RealsenseCamera::open(RealsenseSettings::recording(&cut)).unwrap_err();
        eprintln!("{err}");
        assert!(
            matches!(err, RealsenseError::BadRecording { .. }),
            "{err:?}"
        );
        assert!(err.to_string().contains("cut.bag"), "{err}");

        // A rosbag2 file (SDK 2.57 and later), whatever its name: format named.
        let sqlite = dir.path().join("view2.bag");
        let mut db = b"SQLite format 3\0".to_vec();
        db.extend_from_slice(&[0u8; 84]);
        std::fs::write(&sqlite, &db).unwrap();
        let err = RealsenseCamera::open(RealsenseSettings::recording(&sqlite)).unwrap_err();
        let msg = err.to_string();
        eprintln!("{msg}");
        assert!(
            matches!(err, RealsenseError::BadRecording { .. }),
            "{err:?}"
        );
        assert!(
            msg.contains("view2.bag")
                && msg.contains("rosbag2 recording (SQLite")
                && msg.contains("2.57")
                && msg.contains("ROS1 bags"),
            "{msg}"
        );

        let junk = dir.path().join("junk.bag");
        std::fs::write(&junk, b"not a bag at all\n").unwrap();
        let err = RealsenseCamera::open(RealsenseSettings::recording(&junk)).unwrap_err();
        eprintln!("{err}");
        assert!(
            matches!(err, RealsenseError::BadRecording { .. }),
            "{err:?}"
        );
    }

    #[test]
    fn live_camera_missing_is_a_typed_error() {
        let serials = connected_serials().unwrap();
        let err = RealsenseCamera::open(RealsenseSettings::live(
            Some("no-such-serial".into()),
            StreamSettings::D435_VGA,
        ))
        .unwrap_err();
        match &err {
            RealsenseError::NoDevice { serial, found } => {
                assert_eq!(serial.as_deref(), Some("no-such-serial"));
                assert_eq!(found, &serials);
            }
            other => panic!("expected NoDevice, got {other:?}"),
        }
        eprintln!("{err}");
        assert!(err.to_string().contains("no-such-serial"), "{err}");
        let first = RealsenseCamera::open(RealsenseSettings::live(None, StreamSettings::D435_VGA));
        if serials.is_empty() {
            assert!(
                matches!(first, Err(RealsenseError::NoDevice { serial: None, .. })),
                "{first:?}"
            );
        } else {
            let mut cam = first.unwrap();
            assert!(matches!(cam.next_frame(), Ok(f) if f.width == 640));
        }
    }
}
