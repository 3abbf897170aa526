//! The topic names, derived once from the namespace and the rig.

use crate::rig::Rig;

/// The namespace used when the config names none.
pub const DEFAULT_NAMESPACE: &str = "/hydraview";

/// One camera's topics.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CameraTopics {
    /// The camera's name in the rig, also its optical frame id.
    pub name: String,
    /// `<ns>/fused/<camera>/image/compressed`: the JPEG chosen for a scan.
    pub fused_image: String,
    /// `<ns>/fused/<camera>/depth`: the depth layer, 32FC1.
    pub fused_depth: String,
    /// `<ns>/<camera>/camera_info`.
    pub camera_info: String,
    /// `<ns>/<camera>/image_raw/compressed`: every captured frame.
    pub raw_image: String,
}

/// Every topic HydraView publishes under one namespace.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Topics {
    /// The namespace, `/`-led, without a trailing `/`.
    pub namespace: String,
    /// `<ns>/points`: each scan, velodyne layout.
    pub points: String,
    /// `<ns>/points_colored`: the colored cloud of each fused frame.
    pub points_colored: String,
    /// `<ns>/sync`: the synchronization decisions of each fused frame.
    pub sync: String,
    /// `<ns>/velodyne_packets`: the raw packets, one VelodyneScan per
    /// revolution.
    pub velodyne_packets: String,
    /// `/tf_static` (global, as ROS 2 tools expect).
    pub tf_static: String,
    /// Per rig camera, clockwise from the front.
    pub cameras: Vec<CameraTopics>,
}

impl Topics {
    /// The topics of `rig` under `namespace` (`""` means
    /// [`DEFAULT_NAMESPACE`]; a missing leading `/` is added, trailing ones
    /// removed).
    pub fn new(namespace: &str, rig: &Rig) -> Topics {
        let trimmed = namespace.trim().trim_matches('/');
        let ns = if namespace.trim().is_empty() {
            DEFAULT_NAMESPACE.to_owned()
        } else if trimmed.is_empty() {
            String::new()
        } else {
            format!("/{trimmed}")
        };
        let cameras = rig
            .cameras
            .iter()
            .map(|c| CameraTopics {
                name: c.name.clone(),
                fused_image: format!("{ns}/fused/{}/image/compressed", c.name),
                fused_depth: format!("{ns}/fused/{}/depth", c.name),
                camera_info: format!("{ns}/{}/camera_info", c.name),
                raw_image: format!("{ns}/{}/image_raw/compressed", c.name),
            })
            .collect();
        Topics {
            points: format!("{ns}/points"),
            points_colored: format!("{ns}/points_colored"),
            sync: format!("{ns}/sync"),
            velodyne_packets: format!("{ns}/velodyne_packets"),
            tf_static: "/tf_static".to_owned(),
            namespace: ns,
            cameras,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_follow_the_namespace_and_the_rig() {
        let rig = crate::rig::Rig::from_toml_str(include_str!("../../config/rig.toml"))
            .expect("shipped rig");
        let t = Topics::new("", &rig);
        assert_eq!(t.points, "/hydraview/points");
        assert_eq!(t.cameras.len(), rig.cameras.len());
        let first = &rig.cameras[0].name;
        assert_eq!(
            t.cameras[0].fused_image,
            format!("/hydraview/fused/{first}/image/compressed")
        );
        assert_eq!(Topics::new("car7/", &rig).points, "/car7/points");
        assert_eq!(Topics::new("/", &rig).points, "/points");
    }
}
