//! Task curricula and the GiGSL stopping rule: GeoCurriculum (Algorithm 2), the object-curriculum
//! baseline of UniDexGrasp, and saturation.

mod geo_curriculum;
mod saturation;

pub use geo_curriculum::{geo_curriculum, object_curriculum, GeoCurriculumConfig};
pub use saturation::{iterations_run, saturated, SATURATION_THRESHOLD};
