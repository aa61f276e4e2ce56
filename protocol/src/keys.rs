//! Zenoh key expressions (DESIGN.md): `tiltfuse/<site>/obs/<camera>`, `tiltfuse/<site>/track`,
//! `tiltfuse/<site>/tracks` (multi-target), `tiltfuse/<site>/status/<node>`.

/// Key of one camera's observations.
pub fn obs_key(site: &str, camera: &str) -> String {
    format!("tiltfuse/{site}/obs/{camera}")
}

/// Subscription to every camera's observations of a site.
pub fn obs_subscription(site: &str) -> String {
    format!("tiltfuse/{site}/obs/**")
}

/// Key of the fused track.
pub fn track_key(site: &str) -> String {
    format!("tiltfuse/{site}/track")
}

/// Key of the multi-target tracker's track list ([`crate::TrackList`]).
pub fn tracks_key(site: &str) -> String {
    format!("tiltfuse/{site}/tracks")
}

/// Key of a mobile camera's carrier pose samples (odometry + gimbal).
pub fn pose_key(site: &str, camera: &str) -> String {
    format!("tiltfuse/{site}/pose/{camera}")
}

/// Status node name of a camera's edge node.
pub fn edge_node_name(camera: &str) -> String {
    format!("edge-{camera}")
}

/// Key of a process's periodic status.
pub fn status_key(site: &str, node: &str) -> String {
    format!("tiltfuse/{site}/status/{node}")
}

/// The camera id an observation key names, if the key is `tiltfuse/<site>/obs/<camera>` with a
/// valid camera id.
pub fn camera_of_obs_key<'a>(site: &str, key: &'a str) -> Option<&'a str> {
    let rest = key
        .strip_prefix("tiltfuse/")?
        .strip_prefix(site)?
        .strip_prefix("/obs/")?;
    crate::observation::is_valid_camera_id(rest).then_some(rest)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_round_trip() {
        assert_eq!(obs_key("s1", "cam2"), "tiltfuse/s1/obs/cam2");
        assert_eq!(
            camera_of_obs_key("s1", &obs_key("s1", "cam2")),
            Some("cam2")
        );
        assert_eq!(camera_of_obs_key("s2", &obs_key("s1", "cam2")), None);
        assert_eq!(camera_of_obs_key("s1", "tiltfuse/s1/obs/a/b"), None);
        assert_eq!(track_key("x"), "tiltfuse/x/track");
        assert_eq!(status_key("x", "fusion"), "tiltfuse/x/status/fusion");
    }
}
