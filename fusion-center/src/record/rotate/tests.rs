//! Tests of rotated recordings: boundaries, naming, no message lost or doubled, each file
//! readable alone, the writer's indexes released, and the checks of a set.
use super::*;
use crate::record::TOPIC_OBS_RAW;
use protocol::wire::encode;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

const T0: u64 = 1_700_000_000_000_000_000;

/// A fresh folder under the system temp dir, removed on drop.
struct TempDir(PathBuf);

impl TempDir {
    fn new(name: &str) -> Self {
        static COUNTER: AtomicU64 = AtomicU64::new(0);
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let dir =
            std::env::temp_dir().join(format!("tiltfuse-rotate-{}-{n}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        Self(dir)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn track(i: u64) -> TrackEstimate {
    let x = i as f64;
    TrackEstimate {
        t_ns: (T0 + i) as i64,
        state: [x, 2.0, -30.0, 1.0, 0.5, 0.0, 0.0, 0.0, 0.1],
        covariance: (0..81).map(|k| k as f64 * 1e-3 + x).collect(),
        pred_t_ns: (T0 + i) as i64 + 200_000_000,
        pred_position: [x + 0.2, 2.1, -30.0],
        pred_covariance: [1.0; 9],
    }
}

/// Sample `i`: its number first (so the test can find it), then bytes that compress poorly.
fn payload(i: u64) -> Vec<u8> {
    let mut x = i.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    let mut out = i.to_le_bytes().to_vec();
    for _ in 0..16 {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        out.extend_from_slice(&x.to_le_bytes());
    }
    out
}

fn sample_number(raw: &[u8]) -> u64 {
    u64::from_le_bytes(raw[..8].try_into().unwrap())
}

fn key(i: u64) -> String {
    format!("tiltfuse/default/obs/cam{}", i % 5)
}

const SAMPLES: u64 = 400;
/// Size boundary of the tests: the header chunk (schemas, channels) alone is about 19 KB.
const LIMIT: u64 = 32 * 1024;

/// Records the same stream as the service would (config, then per sample its raw payload,
/// every 10th a track, every 50th a status), calling `each` after every sample.
fn record_stream(rec: &mut RotatingRecorder, mut each: impl FnMut(&RotatingRecorder, u64)) {
    rec.config(T0, &json!({ "node": "test", "max_future_s": 2.0 }))
        .unwrap();
    for i in 0..SAMPLES {
        let t = T0 + i * 1_000_000;
        rec.observation(t, &key(i), &payload(i), None).unwrap();
        if i % 10 == 9 {
            rec.track(t, &track(i)).unwrap();
        }
        if i % 50 == 49 {
            rec.status(t, &json!({ "i": i })).unwrap();
        }
        each(rec, i);
    }
}

/// The part files of `base` that exist, in order.
fn parts_of(base: &Path) -> Vec<PathBuf> {
    (0..)
        .map(|i| part_path(base, i))
        .take_while(|p| p.exists())
        .collect()
}

fn small_chunks() -> ChunkPolicy {
    ChunkPolicy {
        target_bytes: 1024,
        max_age: Duration::from_secs(3600),
    }
}

fn encoded(tracks: &[(u64, TrackEstimate)]) -> Vec<(u64, Vec<u8>)> {
    tracks
        .iter()
        .map(|(t, x)| (*t, encode(x).unwrap()))
        .collect()
}

#[test]
fn size_rotation_splits_the_stream_without_loss_or_doubling() {
    let dir = TempDir::new("size");
    let base = dir.0.join("fusion.mcap");
    let mut rec =
        RotatingRecorder::create(&base, small_chunks(), Some(RotateAt::Size(LIMIT))).unwrap();
    let mut finished = Vec::new();
    let mut index = 0;
    record_stream(&mut rec, |rec, _| {
        if rec.part_index() != index {
            index = rec.part_index();
            // The finished file's indexes went with its writer; the new writer holds only its
            // header chunk (and at most the one of the sample that opened it).
            assert!(rec.chunks() <= 2, "after rotation: {} chunks", rec.chunks());
            finished.push(rec.last_finished().unwrap().1);
        }
    });
    rec.finish().unwrap();
    let plain_path = dir.0.join("plain.mcap");
    let mut plain = RotatingRecorder::create(&plain_path, small_chunks(), None).unwrap();
    record_stream(&mut plain, |_, _| {});
    plain.flush_chunk().unwrap();
    let counted = plain.chunks();
    let plain_summary = plain.finish().unwrap();
    // The recorder's count is the writer's number of chunk indexes.
    assert_eq!(plain_summary.chunks, counted);

    let files = parts_of(&base);
    assert!(files.len() >= 4, "{files:?}");
    assert_eq!(finished.len(), files.len() - 1);
    assert!(
        !base.exists(),
        "with rotation only the numbered files are written"
    );
    assert_eq!(
        files[1].file_name().unwrap().to_str().unwrap(),
        "fusion-0001.mcap"
    );
    // The writer's indexes are bounded by one file's: each finished file held a few chunk
    // indexes, while the unrotated file's writer held all of them until the end.
    let most = finished.iter().map(|s| s.chunks).max().unwrap();
    assert!(most <= 40, "{finished:?}");
    assert!(
        plain_summary.chunks > 3 * most,
        "{plain_summary:?} vs {most}"
    );
    for s in &finished {
        assert!(s.bytes >= LIMIT && s.bytes < 2 * LIMIT, "{s:?}");
    }

    // Each file alone: complete, numbered, with the configuration.
    let plain_rec = read_recording(&plain_path).unwrap();
    let mut union = Vec::new();
    for (i, file) in files.iter().enumerate() {
        let alone = read_recording(file).unwrap();
        assert!(
            !alone.truncated,
            "{}: {:?}",
            file.display(),
            alone.stop_reason
        );
        let part = alone.part.as_ref().unwrap();
        assert_eq!(part.index as usize, i);
        assert_eq!(part.config_copy, i > 0);
        assert_eq!(alone.config, plain_rec.config, "{}", file.display());
        assert_eq!(alone.counts[TOPIC_PART], 1);
        union.extend(alone.observations);
    }
    // Every sample in exactly one file, in order.
    let numbers: Vec<u64> = union.iter().map(|(_, _, raw)| sample_number(raw)).collect();
    assert_eq!(numbers, (0..SAMPLES).collect::<Vec<_>>());
    assert_eq!(union, plain_rec.observations);

    // The set, given in any order, reads as the unrotated recording.
    let mut shuffled = files.clone();
    shuffled.reverse();
    shuffled.swap(0, 1);
    let set = read_recording_set(&shuffled).unwrap();
    assert_eq!(set.part.as_ref().unwrap().index, 0);
    assert_eq!(set.observations, plain_rec.observations);
    assert_eq!(encoded(&set.tracks), encoded(&plain_rec.tracks));
    assert_eq!(set.config, plain_rec.config);
    assert_eq!(set.counts, plain_rec.counts);
    assert_eq!(set.counts[TOPIC_OBS_RAW], SAMPLES);
    assert!(!set.truncated);
}

#[test]
fn time_rotation_follows_the_injected_clock() {
    let dir = TempDir::new("time");
    let base = dir.0.join("rec.mcap");
    let start = Instant::now();
    let ms = Arc::new(AtomicU64::new(0));
    let now = ms.clone();
    let clock = Box::new(move || start + Duration::from_millis(now.load(Ordering::Relaxed)));
    let mut rec = RotatingRecorder::create(
        &base,
        ChunkPolicy::default(),
        Some(RotateAt::Every(Duration::from_secs(1))),
    )
    .unwrap()
    .with_clock(clock);
    for i in 0..100u64 {
        // Sample i arrives at i × 100 ms: a new file at every 10th.
        ms.store(i * 100, Ordering::Relaxed);
        rec.observation(T0 + i, &key(i), &payload(i), None).unwrap();
        rec.track(T0 + i, &track(i)).unwrap();
    }
    rec.finish().unwrap();
    let files = parts_of(&base);
    assert_eq!(files.len(), 10, "{files:?}");
    for (k, file) in files.iter().enumerate() {
        let alone = read_recording(file).unwrap();
        let numbers: Vec<u64> = alone
            .observations
            .iter()
            .map(|(_, _, raw)| sample_number(raw))
            .collect();
        let k = k as u64;
        assert_eq!(numbers, (10 * k..10 * k + 10).collect::<Vec<_>>());
        // A sample's track stays in the file of its raw payload.
        assert_eq!(alone.tracks.len(), 10);
        assert_eq!(alone.part.unwrap().messages_before, k * 30);
        assert_eq!(alone.config, None);
    }
}

#[test]
fn a_boundary_below_the_header_still_puts_one_sample_in_each_file() {
    let dir = TempDir::new("tiny");
    let base = dir.0.join("x");
    let mut rec =
        RotatingRecorder::create(&base, ChunkPolicy::default(), Some(RotateAt::Size(1))).unwrap();
    for i in 0..5 {
        rec.observation(T0 + i, &key(i), &payload(i), None).unwrap();
    }
    rec.finish().unwrap();
    let files = parts_of(&base);
    assert_eq!(files[0].file_name().unwrap(), "x-0000");
    assert_eq!(files.len(), 5);
    let set = read_recording_set(&files).unwrap();
    let numbers: Vec<u64> = set
        .observations
        .iter()
        .map(|o| sample_number(&o.2))
        .collect();
    assert_eq!(numbers, vec![0, 1, 2, 3, 4]);
}

fn error_text(paths: &[PathBuf]) -> String {
    match read_recording_set(paths) {
        Ok(_) => panic!("{paths:?} was accepted"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn sets_that_are_not_one_recording_are_refused() {
    let dir = TempDir::new("sets");
    let write = |name: &str| {
        let base = dir.0.join(name);
        let mut rec =
            RotatingRecorder::create(&base, small_chunks(), Some(RotateAt::Size(LIMIT))).unwrap();
        record_stream(&mut rec, |_, _| {});
        rec.finish().unwrap();
        parts_of(&base)
    };
    let a = write("a.mcap");
    let b = write("b.mcap");
    assert!(a.len() >= 3 && b.len() >= 3);

    let gap = error_text(&[a[0].clone(), a[2].clone()]);
    assert!(gap.contains("part 1 is missing"), "{gap}");
    let twice = error_text(&[a[0].clone(), a[1].clone(), a[1].clone()]);
    assert!(twice.contains("and so is"), "{twice}");
    let mixed = error_text(&[a[0].clone(), b[1].clone()]);
    assert!(mixed.contains("another recording"), "{mixed}");
    let plain = dir.0.join("plain.mcap");
    let mut rec = RotatingRecorder::create(&plain, small_chunks(), None).unwrap();
    record_stream(&mut rec, |_, _| {});
    rec.finish().unwrap();
    let unrotated = error_text(&[plain.clone(), a[1].clone()]);
    assert!(
        unrotated.contains("not a file of a rotated recording"),
        "{unrotated}"
    );
    // A middle part cut short (its footer and tail lost).
    let bytes = std::fs::read(&a[1]).unwrap();
    let cut = dir.0.join("cut-0001.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let early = error_text(&[a[0].clone(), cut, a[2].clone()]);
    assert!(early.contains("ends early"), "{early}");
    assert!(error_text(&[]).contains("no recording file"));

    // One later part on its own reads, with the configuration copy and its part number.
    let alone = read_recording_set(std::slice::from_ref(&a[1])).unwrap();
    assert_eq!(alone.part.as_ref().unwrap().index, 1);
    assert!(alone.config.is_some());
    assert!(!alone.counts.contains_key(TOPIC_PART));
    assert!(!alone.counts.contains_key(TOPIC_CONFIG));
    // The parts from 1 on form a set too (the earlier file was deleted).
    let tail = read_recording_set(&a[1..]).unwrap();
    assert_eq!(tail.part.unwrap().index, 1);
    // An unrotated file alone reads as before.
    assert!(read_recording_set(&[plain]).unwrap().part.is_none());
}

#[test]
fn boundaries_parse_and_bad_ones_name_the_forms() {
    let ok = |s: &str| s.parse::<RotateAt>().unwrap();
    assert_eq!(ok("30s"), RotateAt::Every(Duration::from_secs(30)));
    assert_eq!(ok("10m"), RotateAt::Every(Duration::from_secs(600)));
    assert_eq!(ok("1h"), RotateAt::Every(Duration::from_secs(3600)));
    assert_eq!(ok("256MiB"), RotateAt::Size(256 << 20));
    assert_eq!(ok("1GiB"), RotateAt::Size(1 << 30));
    assert_eq!(ok("500MB"), RotateAt::Size(500_000_000));
    assert_eq!(ok("4 KiB"), RotateAt::Size(4096));
    assert_eq!(ok("64kb"), RotateAt::Size(64_000));
    assert_eq!(ok("100B"), RotateAt::Size(100));
    for bad in [
        "",
        "10",
        "0m",
        "0MiB",
        "-1m",
        "1.5h",
        "10M",
        "10x",
        "m",
        "10 minutes",
        "99999999999999999999GiB",
    ] {
        let err = bad.parse::<RotateAt>().unwrap_err().to_string();
        assert!(
            err.contains("`10m`") && err.contains("`256MiB`"),
            "{bad}: {err}"
        );
    }
    assert_eq!(ok("10m").to_string(), "600s");
}

#[test]
fn part_names_put_the_number_before_the_extension() {
    let p = |base: &str, i| part_path(Path::new(base), i).display().to_string();
    assert_eq!(p("fusion.mcap", 0), "fusion-0000.mcap");
    assert_eq!(p("/data/run.1.mcap", 12), "/data/run.1-0012.mcap");
    assert_eq!(p("rec", 3), "rec-0003");
    assert_eq!(p("fusion.mcap", 12345), "fusion-12345.mcap");
}
