//! Geometry of the task objects: the Chamfer distance, the point-cloud autoencoder whose frozen
//! encoder gives the 64-d feature `z` (UniDexGrasp++ sec. 4.2, eq. 5), and the first-frame clouds
//! it is trained on.

mod autoencoder;
mod chamfer;
mod dataset;

pub use autoencoder::{mean_shape_baseline, AeConfig, AeFit, PointCloudAe, INPUT_SCALE};
pub use chamfer::chamfer;
pub use dataset::object_clouds;
