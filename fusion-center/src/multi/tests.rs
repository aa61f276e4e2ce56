//! Unit tests of the multi-target tracker: association, births, confirmation, deaths, class
//! rejection, camera-state sharing and the replay, on simulated 3-camera scenes.
use super::*;
use crate::replay::ReplayOptions;
use protocol::ObjectClass;

mod sim;
use sim::*;

/// The gate statistic the multi-tracker associates with is the single-target update's: the
/// `d²` of `gate_costs` is the `d²` of the fused outcome (alone or beside another detection),
/// a detection 50 m off is rejected, and a tracker without a track gives no costs.
#[test]
fn gate_costs_agree_with_the_update() {
    let mut sim = Sim::new(true, 1);
    let target = |k: usize| Vector3::new(0.0, 3.0 * t_of(k), -30.0);
    let mut tr = Tracker::new(FilterConfig::default()).unwrap();
    assert!(tr
        .clone()
        .gate_costs(&sim.frame(0, &uavs(&[target(0)])))
        .is_empty());
    let n = frames_for(3.0);
    for k in 0..n {
        tr.process(&sim.frame(k, &uavs(&[target(k)]))).unwrap();
    }
    assert!(tr.has_track());
    for k in n..n + 6 {
        let far = target(k) + Vector3::new(0.0, 50.0, 0.0);
        let both = sim.frame(k, &uavs(&[target(k), far]));
        let costs = tr.clone().gate_costs(&both);
        assert_eq!(costs.len(), 2);
        assert_eq!(costs[0].dof, 3, "bearing and range");
        assert_eq!(costs[1].decision, GateDecision::Reject, "{:?}", costs[1]);
        assert!(costs[1].d2 > 100.0 * costs[0].d2, "{costs:?}");
        let single = Observation {
            detections: vec![both.detections[0].clone()],
            ..both
        };
        let alone = tr.clone().gate_costs(&single);
        let outcome = tr.process(&single).unwrap().outcome;
        let StepOutcome::Fused { d2, decision, .. } = outcome else {
            panic!("not fused: {outcome:?}");
        };
        for c in [costs[0], alone[0]] {
            assert!((c.d2 - d2).abs() <= 1e-9 * d2, "{} vs {d2}", c.d2);
            assert_eq!(c.decision, decision);
        }
    }
}

/// The update that follows a gate pass takes the pass's block statistics: bit for bit the
/// state, covariance and report of an update that computes them itself. A frame from another
/// pose, or a state changed in between, computes them anew.
#[test]
fn the_update_reuses_the_gate_pass_exactly() {
    let mut sim = Sim::new(true, 1);
    let target = |k: usize| Vector3::new(0.0, 3.0 * t_of(k), -30.0);
    let mut tr = Tracker::new(FilterConfig::default()).unwrap();
    let n = frames_for(3.0);
    for k in 0..n {
        tr.process(&sim.frame(k, &uavs(&[target(k)]))).unwrap();
    }
    let bits = |t: &Tracker| {
        let mut v: Vec<u64> = t.state().iter().map(|x| x.to_bits()).collect();
        v.extend(t.covariance().iter().map(|x| x.to_bits()));
        v
    };
    for k in n..n + 6 {
        let far = target(k) + Vector3::new(0.0, 50.0, 0.0);
        let both = sim.frame(k, &uavs(&[target(k), far]));
        let one = with_one(&both, &both.detections[0]);
        let mut fresh = tr.clone();
        let plain = fresh.process(&one).unwrap();
        assert_eq!(fresh.block_cache_hits(), 0);
        let mut cached = tr.clone();
        cached.gate_costs(&both);
        let reused = cached.process(&one).unwrap();
        assert_eq!(cached.block_cache_hits(), 1, "frame {k}");
        assert_eq!(reused, plain);
        assert_eq!(bits(&cached), bits(&fresh));
        // Another pose: computed anew.
        let mut moved = one.clone();
        moved.cam_position[0] += 0.5;
        let mut a = tr.clone();
        a.gate_costs(&both);
        a.process(&moved).unwrap();
        assert_eq!(a.block_cache_hits(), 0);
        // A state changed between the pass and the update (predicted 1 ms on).
        let mut b = tr.clone();
        b.gate_costs(&both);
        let later = Observation {
            t_capture: protocol::CaptureTime(one.t_capture.ns() + 1_000_000),
            ..one.clone()
        };
        b.process(&later).unwrap();
        assert_eq!(b.block_cache_hits(), 0, "a stale entry was used");
        tr.process(&one).unwrap();
    }
}

/// Two targets 40 m apart seen with range: from 1.5 s on exactly two confirmed tracks whose
/// IDs never change, each within 2 m of its target (1 m after 5 s); few births, no death.
#[test]
fn two_separated_targets_keep_their_ids() {
    let mut mt = multi(MultiConfig::default());
    let mut ids: Option<[u32; 2]> = None;
    for (k, obs) in separated_observations().iter().enumerate() {
        mt.process(obs).unwrap();
        let t = t_of(k);
        if t < 1.5 {
            continue;
        }
        assert_eq!(confirmed(&mt).len(), 2, "t = {t}: {:?}", confirmed(&mt));
        // The camera attitude errors are estimated along: ~1.3 m off at first, less later.
        let tol = if t < 5.0 { 2.0 } else { 1.0 };
        let now = separated(t).map(|p| {
            let (id, d) = nearest(&mt, &p).unwrap();
            assert!(d < tol, "t = {t}: track {id} is {d} m from its target");
            id
        });
        assert_ne!(now[0], now[1]);
        assert_eq!(*ids.get_or_insert(now), now, "t = {t}: ID switch");
    }
    let c = mt.counters();
    assert!(c.births <= 4 && c.confirmed_deaths == 0, "{c:?}");
}

/// Two targets on straight lines crossing at 3 m closest approach (±5 m/s, at 5 s): the track
/// that followed each target 1 s before the crossing follows it from 1 s after it to the end
/// (nearer to it than to the other, within 3 m), with and without range.
#[test]
fn crossing_targets_keep_their_ids() {
    let truth = |t: f64| {
        [
            Vector3::new(-25.0 + 5.0 * t, -1.5, -30.0),
            Vector3::new(25.0 - 5.0 * t, 1.5, -30.0),
        ]
    };
    for with_range in [true, false] {
        let obs = Sim::new(with_range, 3).run(frames_for(10.0), |_, t| uavs(&truth(t)));
        let mut mt = multi(MultiConfig::default());
        let mut ids: Option<[u32; 2]> = None;
        for (k, o) in obs.iter().enumerate() {
            mt.process(o).unwrap();
            let (t, p) = (t_of(k), truth(t_of(k)));
            if t >= 4.0 && ids.is_none() {
                let [a, b] = p.map(|p| nearest(&mt, &p).expect("a track"));
                assert!(a.1 < 3.0 && b.1 < 3.0 && a.0 != b.0, "{a:?} {b:?}");
                ids = Some([a.0, b.0]);
            }
            if t < 6.0 {
                continue;
            }
            let now = confirmed(&mt);
            for (n, id) in ids.unwrap().iter().enumerate() {
                let Some((_, q)) = now.iter().find(|c| c.0 == *id) else {
                    panic!("range {with_range}, t = {t}: track {id} gone: {now:?}");
                };
                let (own, other) = ((q - p[n]).norm(), (q - p[1 - n]).norm());
                assert!(
                    own < 3.0 && own < other,
                    "range {with_range}, t = {t}: track {id} of target {n}: {own} m from it, \
                     {other} m from the other"
                );
            }
        }
    }
}

/// Bearing-only detections of two targets from three cameras (each listing them in the same
/// order): rays of different targets meet at ghost points; no confirmed track may stay a
/// ghost (> 5 m from both targets) for more than 1 s, and at the end exactly the two real
/// tracks remain.
#[test]
fn bearing_only_ghosts_are_not_kept() {
    let truth = |t: f64| {
        [
            Vector3::new(-10.0 + 1.0 * t, 10.0, -30.0),
            Vector3::new(15.0, -10.0 + 1.5 * t, -25.0),
        ]
    };
    let obs = Sim::new(false, 4).run(frames_for(8.0), |_, t| uavs(&truth(t)));
    let mut mt = multi(MultiConfig::default());
    // Per confirmed track: since when it has been a ghost.
    let mut ghost_since: BTreeMap<u32, f64> = BTreeMap::new();
    for (k, o) in obs.iter().enumerate() {
        mt.process(o).unwrap();
        let (t, p) = (t_of(k), truth(t_of(k)));
        let mut ghosts = BTreeMap::new();
        for (id, q) in confirmed(&mt) {
            if p.iter().all(|p| (q - p).norm() > 5.0) {
                let since = *ghost_since.get(&id).unwrap_or(&t);
                assert!(
                    t - since <= 1.0,
                    "t = {t}: track {id} at {q:?} is a ghost since {since}"
                );
                ghosts.insert(id, since);
            }
        }
        ghost_since = ghosts;
    }
    let (end, p) = (confirmed(&mt), truth(t_of(obs.len() - 1)));
    assert_eq!(end.len(), 2, "{end:?}");
    for q in &p {
        assert!(
            end.iter().any(|(_, e)| (e - q).norm() < 3.0),
            "{end:?} vs {p:?}"
        );
    }
}

/// A target classed as a bird in 4 of 5 detections (every 5th frame a UAV) never gives a
/// confirmed track, while a UAV 40 m beside it does. Its UAV-classed detections do start
/// tentative tracks, which its bird detections kill; also with an M-of-N (3 of 24) that the
/// bird's UAV detections alone would meet.
#[test]
fn birds_are_never_confirmed() {
    for confirm_hits in [12, 3] {
        let obs = Sim::new(true, 5).run(frames_for(6.0), |k, t| {
            let [uav, bird] = separated(t);
            vec![
                (uav, UAV),
                (bird, if k % 5 == 0 { UAV } else { ObjectClass::Bird }),
            ]
        });
        let mut mt = multi(MultiConfig {
            confirm_hits,
            ..MultiConfig::default()
        });
        let mut bird_births = 0;
        for (k, o) in obs.iter().enumerate() {
            let step = mt.process(o).unwrap();
            let (t, [uav, bird]) = (t_of(k), separated(t_of(k)));
            let born = mt.tracks().iter().filter(|tr| step.born.contains(&tr.id()));
            bird_births += born
                .filter(|tr| (pos(tr.tracker()) - bird).norm() < 5.0)
                .count();
            let tracks = confirmed(&mt);
            let at_bird = tracks.iter().find(|(_, q)| (q - bird).norm() < 10.0);
            assert!(
                at_bird.is_none(),
                "hits {confirm_hits}, t = {t}: bird confirmed {at_bird:?}"
            );
            if t > 1.0 {
                assert_eq!(tracks.len(), 1, "hits {confirm_hits}, t = {t}: {tracks:?}");
                assert!((tracks[0].1 - uav).norm() < 2.0);
            }
        }
        assert!(
            bird_births > 0,
            "hits {confirm_hits}: the bird never started a track"
        );
        assert!(mt.counters().tentative_deaths > 0);
    }
}

/// A confirmed target whose detections stop at 4 s (the other one is still seen) dies after
/// `confirmed_timeout_s` since its last detection, within one frame; when it comes back at
/// 6.5 s it is confirmed again within 1 s under a new ID, never a reused one.
#[test]
fn lost_targets_die_and_ids_are_not_reused() {
    let m = MultiConfig::default();
    let (stop, back) = (frames_for(4.0), frames_for(6.5));
    let obs = Sim::new(true, 6).run(frames_for(9.0), |k, t| {
        let [a, b] = separated(t);
        uavs(&[a, b][..if (stop..back).contains(&k) { 1 } else { 2 }])
    });
    let mut mt = multi(m.clone());
    let (mut id_a, mut id_b, mut died_at, mut reborn) = (0, 0, None, None);
    for (k, o) in obs.iter().enumerate() {
        let step = mt.process(o).unwrap();
        let (t, [a, b]) = (t_of(k), separated(t_of(k)));
        if k == stop - 1 {
            (id_a, id_b) = (nearest(&mt, &a).unwrap().0, nearest(&mt, &b).unwrap().0);
            assert_ne!(id_a, id_b);
        }
        if step.died.contains(&id_b) {
            died_at = Some(t);
        }
        assert!(
            !step.died.contains(&id_a),
            "t = {t}: the seen target's track died"
        );
        if let Some((id, _)) = nearest(&mt, &b).filter(|n| k > back && n.1 < 2.0) {
            reborn.get_or_insert((id, t));
        }
    }
    let (died_at, t_last) = (died_at.expect("the lost track died"), t_of(stop - 1));
    let timeout = m.confirmed_timeout_s;
    assert!(
        died_at > t_last + timeout && died_at <= t_last + timeout + t_of(1) + 1e-9,
        "last detection at {t_last} s, died at {died_at} s"
    );
    let (id, t) = reborn.expect("the returning target is tracked again");
    assert!(t < t_of(back) + 1.0, "confirmed again only at {t}");
    assert!(id > id_a.max(id_b), "new ID {id}, old ones {id_a}, {id_b}");
    assert_eq!(mt.counters().confirmed_deaths, 1, "{:?}", mt.counters());
    assert_eq!(confirmed(&mt).len(), 2);
}

/// Something only camera 0 sees (with range, at a fixed place) never starts a track, let
/// alone confirms one, while a target all three cameras see is confirmed; also with an M-of-N
/// (4 of 24) that camera 0's hits alone (8 of 24) would meet.
#[test]
fn one_camera_alone_never_confirms() {
    let phantom = Vector3::new(10.0, 30.0, -20.0);
    for confirm_hits in [12, 4] {
        let obs = Sim::new(true, 7).run(frames_for(5.0), |k, t| {
            let a = separated(t)[0];
            uavs(&[a, phantom][..if cam_of(k) == 0 { 2 } else { 1 }])
        });
        let mut mt = multi(MultiConfig {
            confirm_hits,
            confirm_cameras: 2,
            ..Default::default()
        });
        for (k, o) in obs.iter().enumerate() {
            mt.process(o).unwrap();
            for tr in mt.tracks() {
                let d = (pos(tr.tracker()) - phantom).norm();
                assert!(
                    d > 10.0,
                    "hits {confirm_hits}, t = {}: track at the phantom",
                    t_of(k)
                );
            }
        }
        assert_eq!(confirmed(&mt).len(), 1);
        // The phantom was offered to the birth pool at every frame of camera 0.
        assert!(mt.counters().birth_offers >= obs.len() as u64 / 3);
    }
}

/// A false detection that camera 0 sees at every frame and camera 1 sees once (frame 91) is
/// born from the pair but not confirmed: only cameras fused into a track count towards
/// `confirm_cameras`, not the birth's other camera (review item: with the birth's two cameras
/// counted, `confirm_hits = 8` confirmed it at about 1.1 s, camera 0 alone keeping it).
#[test]
fn a_birth_pair_alone_does_not_meet_the_camera_rule() {
    let phantom = Vector3::new(10.0, 30.0, -20.0);
    let obs = Sim::new(true, 5).run(frames_for(4.0), |k, t| {
        let a = separated(t)[0];
        let seen = cam_of(k) == 0 || k == 91;
        uavs(&[a, phantom][..if seen { 2 } else { 1 }])
    });
    let mut mt = multi(MultiConfig {
        confirm_hits: 8,
        ..Default::default()
    });
    let mut born_at_phantom = false;
    for (k, o) in obs.iter().enumerate() {
        mt.process(o).unwrap();
        for tr in mt.tracks() {
            let at_phantom = (pos(tr.tracker()) - phantom).norm() < 10.0;
            born_at_phantom |= at_phantom;
            assert!(
                !(at_phantom && tr.status() == TrackStatus::Confirmed),
                "t = {}: the phantom was confirmed",
                t_of(k)
            );
        }
    }
    assert!(born_at_phantom, "the pair never gave a tentative track");
    assert_eq!(confirmed(&mt).len(), 1);
}

/// The confirmation rule itself (`confirm`): a tentative track (with range) with enough hits
/// fused from one camera stays tentative while two cameras have reported, is confirmed with
/// two, and with one camera reported the requirement is capped at one.
#[test]
fn confirmation_needs_distinct_cameras() {
    let m = MultiConfig::default();
    let mut sim = Sim::new(true, 11);
    let first = [0, 1].map(|k| sim.frame(k, &uavs(&separated(0.0)[..1])));
    for (reported, cameras, expected) in [
        (2, &[0][..], TrackStatus::Tentative),
        (2, &[0, 1][..], TrackStatus::Confirmed),
        (1, &[0][..], TrackStatus::Confirmed),
    ] {
        let mut mt = multi(m.clone());
        first.iter().for_each(|o| assert!(mt.process(o).is_ok()));
        assert_eq!(mt.tracks.len(), 1, "a birth from cameras 0 and 1");
        mt.camera_ids.truncate(reported);
        let tr = &mut mt.tracks[0];
        assert_eq!(tr.status, TrackStatus::Tentative);
        // The window's hits, spread over `cameras` in turn.
        tr.recent = (0..m.confirm_window)
            .map(|k| Support::Fused(cameras[k % cameras.len()]))
            .collect();
        let (fused, born, confirmed, died) = (vec![], vec![], vec![], vec![]);
        let mut step = MultiStep {
            camera: 0,
            fused,
            born,
            confirmed,
            died,
        };
        mt.confirm(&mut step);
        assert_eq!(
            mt.tracks[0].status, expected,
            "{reported} cameras, {cameras:?}"
        );
        assert_eq!(
            step.confirmed.is_empty(),
            expected == TrackStatus::Tentative
        );
    }
}

/// Confirmed tracks choose first: a tentative duplicate of a confirmed track whose gate cost
/// for the next detection is lower (inflated position covariance) does not get it.
#[test]
fn confirmed_tracks_take_detections_first() {
    let mut sim = Sim::new(true, 10);
    let obs = sim.run(frames_for(1.0), |_, t| uavs(&separated(t)[..1]));
    let mut mt = multi(MultiConfig::default());
    for o in &obs {
        mt.process(o).unwrap();
    }
    let (k, anchor) = (obs.len(), mt.anchor().expect("confirmed").clone());
    let mut copy = anchor.clone();
    let mut p = copy.tracker.covariance().clone();
    (0..3).for_each(|i| p[(i, i)] += 25.0);
    copy.tracker
        .overwrite_state(copy.tracker.state().clone(), p)
        .unwrap();
    (copy.id, copy.status) = (99, TrackStatus::Tentative);
    mt.tracks.push(copy.clone());
    let next = sim.frame(k, &uavs(&separated(t_of(k))[..1]));
    let (c_anchor, c_copy) = (
        anchor.tracker.clone().gate_costs(&next),
        copy.tracker.gate_costs(&next),
    );
    assert!(c_copy[0].d2 < c_anchor[0].d2, "{c_copy:?} vs {c_anchor:?}");
    assert_eq!(mt.process(&next).unwrap().fused, vec![(anchor.id, 0)]);
}

/// The configuration's ranges, and what `process` refuses without counting a frame or
/// panicking: an observation older than the last one, and an invalid one (NaN azimuth).
#[test]
fn invalid_configs_and_observations_are_refused() {
    assert!(MultiConfig::default().validate().is_ok());
    let with = |f: &dyn Fn(&mut MultiConfig)| {
        let mut c = MultiConfig::default();
        f(&mut c);
        c
    };
    // A refused configuration and the field its error must name.
    let refused = |name: &str, cfg: MultiConfig| {
        let err = cfg.validate().expect_err(name).to_string();
        assert!(err.contains(name), "{name}: {err}");
        assert!(MultiTracker::new(FilterConfig::default(), cfg).is_err());
    };
    refused("multi.confirm_hits", with(&|c| c.confirm_hits = 0));
    refused(
        "multi.imm_per_track",
        with(&|c| {
            c.imm_per_track = true;
            c.association = Association::JpdaStar;
        }),
    );
    assert!(with(&|c| c.imm_per_track = true).validate().is_ok());
    // `confirm_window < confirm_hits` may be blamed on either field.
    refused(
        "multi.confirm_",
        with(&|c| c.confirm_window = c.confirm_hits - 1),
    );
    for v in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        refused(
            "multi.tentative_timeout_s",
            with(&|c| c.tentative_timeout_s = v),
        );
        refused(
            "multi.confirmed_timeout_s",
            with(&|c| c.confirmed_timeout_s = v),
        );
    }
    for v in [0.0, 1.0, 1.5, -0.1, f64::NAN] {
        refused(
            "multi.merge_probability",
            with(&|c| c.merge_probability = v),
        );
    }
    let edge = with(&|c| (c.confirm_hits, c.confirm_window, c.merge_probability) = (1, 1, 0.5));
    assert!(edge.validate().is_ok());

    let (mut sim, p) = (Sim::new(true, 8), uavs(&separated(0.0)[..1]));
    let mut mt = multi(MultiConfig::default());
    mt.process(&sim.frame(1, &p)).unwrap();
    let older = mt.process(&sim.frame(0, &p));
    assert_eq!(
        older,
        Err(StepError::OutOfOrder {
            t: T0,
            filter_t: T0 + FRAME_NS
        })
    );
    let mut nan = sim.frame(2, &p);
    nan.detections[0].az.value = f64::NAN;
    assert!(matches!(mt.process(&nan), Err(StepError::Invalid(_))));
    assert_eq!(mt.counters().frames, 1);
    assert_eq!(mt.time(), Some(CaptureTime(T0 + FRAME_NS)));
    // Still working: the next camera's frame gives the birth.
    assert_eq!(mt.process(&sim.frame(2, &p)).unwrap().born.len(), 1);
}

/// A track born (at 3 s) once another is confirmed starts with the anchor's attitude-error
/// estimate and variance for every camera (the cameras have real attitude errors, so the
/// estimates are not zero); without sharing it starts at zero.
#[test]
fn new_tracks_take_the_anchors_camera_states() {
    let start_b = frames_for(3.0);
    for share in [true, false] {
        let mut sim = Sim::new(true, 9);
        let deg = |d: f64| d.to_radians();
        sim.attitude = [
            Vector3::new(0.0, 0.0, deg(0.6)),
            Vector3::new(0.0, deg(-0.5), 0.0),
            Vector3::new(0.0, deg(0.3), deg(-0.4)),
        ];
        let obs = sim.run(frames_for(3.5), |k, t| {
            uavs(&separated(t)[..if k < start_b { 1 } else { 2 }])
        });
        let mut mt = multi(MultiConfig {
            share_camera_states: share,
            ..Default::default()
        });
        let mut checked = false;
        for o in &obs {
            let step = mt.process(o).unwrap();
            let Some(&id) = step.born.iter().find(|id| **id != 1) else {
                continue;
            };
            let new = mt.tracks().iter().find(|t| t.id() == id).unwrap().tracker();
            let anchor = mt
                .anchor()
                .expect("the first target is confirmed")
                .tracker();
            for cam in mt.camera_ids() {
                let ca = anchor.camera_index(cam).unwrap();
                let e = anchor.attitude_error(ca);
                assert!(e.norm() > 1e-4, "the anchor learnt nothing of {cam}: {e:?}");
                let got = new.camera_index(cam).map(|c| (c, new.attitude_error(c)));
                if share {
                    let (c, g) = got.expect("the camera is taken");
                    assert_eq!(g, e, "{cam}");
                    let (i, j) = (new.layout().attitude(c), anchor.layout().attitude(ca));
                    assert_eq!(new.covariance()[(i, i)], anchor.covariance()[(j, j)]);
                } else {
                    assert!(
                        got.is_none_or(|g| g.1 == Vector3::zeros()),
                        "{cam}: {got:?}"
                    );
                }
            }
            checked = true;
            break;
        }
        assert!(checked, "share {share}: no second track was born");
    }
}

/// The multi-target replay of observations in capture order gives, after every frame, one
/// row per confirmed track of the tracker run by hand, all at the frame's capture time; its
/// lives list exactly the confirmed IDs as confirmed, never before their birth.
#[test]
fn replay_reports_the_confirmed_tracks_of_each_frame() {
    let obs = separated_observations();
    let (cfg, m) = (FilterConfig::default(), MultiConfig::default());
    let out = replay::replay_multi(&obs, &cfg, &m, ReplayOptions::default()).unwrap();
    assert!(out.refused.is_empty() && out.too_late == 0 && out.duplicates == 0);
    let mut mt = multi(m);
    let (mut rows, mut ids) = (out.rows.iter(), BTreeSet::new());
    for o in &obs {
        mt.process(o).unwrap();
        for (id, e) in mt.estimates() {
            let row = rows.next().expect("a row per confirmed track and frame");
            assert_eq!(row.track_id, Some(id));
            assert_eq!(row.row, protocol::files::EstimateRow::from(&e));
            assert_eq!(
                row.row.t_ns,
                o.t_capture.ns(),
                "row at another time than its frame"
            );
            ids.insert(id);
        }
    }
    assert!(rows.next().is_none(), "more rows than confirmed tracks");
    assert_eq!((out.counters, ids.len()), (mt.counters(), 2));
    let lives = &out.lives;
    let confirmed: BTreeSet<u32> = lives
        .iter()
        .filter(|l| l.confirmed_ns.is_some())
        .map(|l| l.id)
        .collect();
    assert_eq!(confirmed, ids);
    assert!(lives.windows(2).all(|w| w[0].id < w[1].id));
    for l in lives {
        assert!(l.confirmed_ns.is_none_or(|c| c >= l.born_ns), "{l:?}");
        assert!(l.born_ns >= T0 && l.died_ns.is_none(), "{l:?}");
    }
    assert_eq!(out.camera_ids, mt.camera_ids());
}
