//! `docs/foxglove-layout.json` fits what HydraView publishes: every topic a
//! panel names is one of the topics of the shipped rig (so a renamed topic
//! cannot leave the layout showing nothing), every camera has an image
//! panel with its camera_info as calibration (Foxglove draws the colored
//! cloud over it), and the layout tree places exactly the configured panels.

use std::collections::BTreeSet;

use hydraview::export::Topics;
use hydraview::rig::Rig;
use serde_json::Value;

fn collect_leaves(v: &Value, out: &mut Vec<String>) {
    match v {
        Value::String(s) => out.push(s.clone()),
        Value::Object(m) => {
            for k in ["first", "second"] {
                if let Some(c) = m.get(k) {
                    collect_leaves(c, out);
                }
            }
        }
        _ => {}
    }
}

#[test]
fn the_shipped_layout_names_only_published_topics_and_every_camera() {
    let root = env!("CARGO_MANIFEST_DIR");
    let text = std::fs::read_to_string(format!("{root}/docs/foxglove-layout.json")).unwrap();
    let layout: Value = serde_json::from_str(&text).expect("valid JSON");
    let rig = Rig::load(&std::path::Path::new(root).join("config/rig.toml")).unwrap();
    let topics = Topics::new("", &rig);
    let mut published: BTreeSet<String> = [
        topics.points.clone(),
        topics.points_colored.clone(),
        topics.sync.clone(),
        topics.tf_static.clone(),
        topics.velodyne_packets.clone(),
    ]
    .into();
    for c in &topics.cameras {
        published.extend([
            c.fused_image.clone(),
            c.fused_depth.clone(),
            c.camera_info.clone(),
            c.raw_image.clone(),
        ]);
    }

    let panels = layout["configById"].as_object().expect("configById");
    let mut images = BTreeSet::new();
    for (id, cfg) in panels {
        let mut named: Vec<String> = cfg["topics"]
            .as_object()
            .map(|t| t.keys().cloned().collect())
            .unwrap_or_default();
        if let Some(m) = cfg["imageMode"].as_object() {
            for k in ["imageTopic", "calibrationTopic"] {
                if let Some(t) = m.get(k).and_then(Value::as_str) {
                    named.push(t.to_owned());
                }
            }
        }
        for t in &named {
            assert!(
                published.contains(t),
                "panel {id} names `{t}`, which nothing publishes"
            );
        }
        if let Some(img) = cfg["imageMode"]["imageTopic"].as_str() {
            let cam = topics
                .cameras
                .iter()
                .find(|c| c.fused_image == img)
                .unwrap_or_else(|| panic!("panel {id}: {img} is no fused image"));
            assert_eq!(
                cfg["imageMode"]["calibrationTopic"].as_str(),
                Some(cam.camera_info.as_str()),
                "panel {id}"
            );
            images.insert(cam.name.clone());
        }
    }
    let cameras: BTreeSet<String> = rig.cameras.iter().map(|c| c.name.clone()).collect();
    assert_eq!(images, cameras, "one image panel per rig camera");
    let mut placed = Vec::new();
    collect_leaves(&layout["layout"], &mut placed);
    let placed: BTreeSet<String> = placed.into_iter().collect();
    let configured: BTreeSet<String> = panels.keys().cloned().collect();
    assert_eq!(
        placed, configured,
        "the layout tree places the configured panels"
    );
}
