//! Shared test fixtures.
#![allow(dead_code)]

use std::sync::Arc;

use unidex_sim::config::asset_path;
use unidex_sim::hand::HandModel;
use unidex_sim::objects::ObjectShape;
use unidex_sim::{EnvConfig, TaskObject};

pub fn model() -> Arc<HandModel> {
    Arc::new(
        HandModel::from_urdf_file(&asset_path(&EnvConfig::default().hand_urdf))
            .expect("project hand loads"),
    )
}

pub fn cube(half: f32) -> TaskObject {
    TaskObject::new(
        "cube",
        "box",
        ObjectShape::Cuboid {
            half_extents: [half; 3],
        },
        0.1,
        1.0,
    )
    .unwrap()
}

pub fn urdf_text() -> String {
    std::fs::read_to_string(asset_path(&EnvConfig::default().hand_urdf)).unwrap()
}
