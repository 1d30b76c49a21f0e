//! The dexterous hand: URDF model and its instance in a physics world.

mod model;
mod rig;

pub(crate) use model::parse_urdf;
pub use model::{BodyPoint, HandBody, HandJoint, HandModel, HandShape, FINGERTIP_LINKS};
pub use rig::{
    ActuatorConfig, HandRig, HandStructure, RootControl, GROUP_HAND, GROUP_OBJECT, GROUP_TABLE,
};
