//! Object specs, splits and the deterministic library generator.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::category::Category;
use super::error::{ObjectError, Result};
use super::geometry::{build_procedural, ObjectGeometry};
use super::hash::Canon;
use super::params::ShapeParams;

/// Smallest allowed object mass (kg).
pub const MIN_MASS: f32 = 0.03;
/// Largest allowed object mass (kg).
pub const MAX_MASS: f32 = 0.6;
/// Range of sampled densities (kg/m³).
pub const DENSITY_RANGE: (f32, f32) = (200.0, 800.0);
/// Range of sampled friction coefficients (unitless).
pub const FRICTION_RANGE: (f32, f32) = (0.6, 1.2);

/// Dataset split, as in UniDexGrasp++.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Split {
    /// Training instance of a seen category.
    Train,
    /// Held-out instance of a category that also has training instances.
    TestSeenCategory,
    /// Instance of a category that has no training instances.
    TestUnseenCategory,
}

impl Split {
    fn tag(self) -> u8 {
        match self {
            Split::Train => 0,
            Split::TestSeenCategory => 1,
            Split::TestUnseenCategory => 2,
        }
    }
}

/// A cheap description of one object: enough to rebuild its geometry on demand.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObjectSpec {
    /// Procedural category (`None` for user meshes).
    pub category: Option<Category>,
    /// Category name (the procedural name, or the user-given one).
    pub category_name: String,
    /// Index of the instance within its category.
    pub instance: usize,
    /// Unique name, `<category_name>_<instance:04>`, e.g. `mug_0042`.
    pub name: String,
    /// Shape parameters (m).
    pub params: ShapeParams,
    /// Sampled density (kg/m³); 0.0 for user meshes, whose mass is given directly.
    pub density: f32,
    /// Mass (kg): density times the parameter volume estimate, clamped to
    /// [`MIN_MASS`, `MAX_MASS`]; as given for user meshes.
    pub mass: f32,
    /// Coulomb friction coefficient (unitless).
    pub friction: f32,
    /// Dataset split.
    pub split: Split,
}

impl ObjectSpec {
    /// Builds the geometry (collision shape + mesh) in the object frame centred
    /// on the volume centroid. VHACD categories and user meshes use `cache`
    /// (a directory, created if needed) for their convex decomposition.
    pub fn geometry(&self, cache: Option<&Path>) -> Result<ObjectGeometry> {
        build_procedural(&self.params, cache, &self.name)
    }

    /// SHA-256 of a canonical byte encoding of every field (floats by their bits).
    pub fn content_hash(&self) -> [u8; 32] {
        let mut c = Canon::new("objlib/spec/v1");
        c.str(&self.category_name);
        c.u8(self.category.is_some() as u8);
        c.u64(self.instance as u64);
        c.str(&self.name);
        self.params.encode(&mut c);
        c.f32(self.density);
        c.f32(self.mass);
        c.f32(self.friction);
        c.u8(self.split.tag());
        c.finish()
    }

    /// Longest AABB extent (m) from the parameters; `None` for user meshes.
    pub fn longest_extent(&self) -> Option<f32> {
        self.params.extents().map(|e| e[0].max(e[1]).max(e[2]))
    }
}

/// A user mesh to append to the library.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct UserMesh {
    /// Path of the .obj or .stl file.
    pub path: PathBuf,
    /// Category name used for the spec name (`<category_name>_<nnnn>`).
    pub category_name: String,
    /// Uniform scale (file units → m).
    pub scale: f32,
    /// Mass (kg).
    pub mass: f32,
    /// Friction coefficient (unitless).
    pub friction: f32,
    /// Split to put the object in.
    pub split: Split,
}

/// Configuration of [`ObjectLibrary::generate`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LibraryConfig {
    /// Master seed.
    pub seed: u64,
    /// Instances generated for every procedural category.
    pub instances_per_category: usize,
    /// Categories whose instances all go to [`Split::TestUnseenCategory`].
    pub unseen_categories: Vec<Category>,
    /// Fraction of each seen category's instances held out as [`Split::TestSeenCategory`]
    /// (rounded to the nearest count, in [0, 1]).
    pub test_instance_fraction: f32,
    /// Extra user meshes appended after the procedural specs.
    pub user_meshes: Vec<UserMesh>,
}

impl Default for LibraryConfig {
    fn default() -> Self {
        LibraryConfig {
            seed: 0,
            instances_per_category: 140,
            unseen_categories: Category::DEFAULT_UNSEEN.to_vec(),
            test_instance_fraction: 0.15,
            user_meshes: Vec::new(),
        }
    }
}

/// SplitMix64 finaliser: a stable, well-mixing 64-bit permutation.
pub fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE5_E9B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Seed of the RNG stream for (`seed`, category index, instance index, stream tag);
/// independent of any iteration order.
pub fn stream_seed(seed: u64, category: u64, instance: u64, stream: u64) -> u64 {
    let mut h = splitmix64(seed);
    h = splitmix64(h ^ category.wrapping_mul(0xD6E8_FEB8_6659_FD93));
    h = splitmix64(h ^ instance.wrapping_mul(0xA076_1D64_78BD_642F));
    splitmix64(h ^ stream)
}

const STREAM_SHAPE: u64 = 1;
const STREAM_SPLIT: u64 = 2;

/// The generated set of object specs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObjectLibrary {
    /// The configuration used.
    pub config: LibraryConfig,
    /// All specs: procedural ones grouped by category in [`Category::ALL`]
    /// order, then user meshes in the given order.
    pub specs: Vec<ObjectSpec>,
}

impl ObjectLibrary {
    /// Generates every spec deterministically from `config` (no geometry work).
    pub fn generate(config: &LibraryConfig) -> Result<ObjectLibrary> {
        let f = config.test_instance_fraction;
        if !(0.0..=1.0).contains(&f) {
            return Err(ObjectError::InvalidConfig(format!(
                "test_instance_fraction {f} is outside [0, 1]"
            )));
        }
        let n = config.instances_per_category;
        let n_test = ((n as f64) * f as f64).round() as usize;
        let mut specs = Vec::with_capacity(Category::ALL.len() * n + config.user_meshes.len());
        for cat in Category::ALL {
            let ci = cat.index() as u64;
            let unseen = config.unseen_categories.contains(&cat);
            let mut order: Vec<usize> = (0..n).collect();
            order.shuffle(&mut ChaCha8Rng::seed_from_u64(stream_seed(
                config.seed,
                ci,
                u64::MAX,
                STREAM_SPLIT,
            )));
            let mut held_out = vec![false; n];
            for &i in &order[..n_test] {
                held_out[i] = true;
            }
            for (i, &held) in held_out.iter().enumerate() {
                let mut rng =
                    ChaCha8Rng::seed_from_u64(stream_seed(config.seed, ci, i as u64, STREAM_SHAPE));
                let params = ShapeParams::sample(cat, &mut rng);
                let density = rng.random_range(DENSITY_RANGE.0..DENSITY_RANGE.1);
                let friction = rng.random_range(FRICTION_RANGE.0..FRICTION_RANGE.1);
                let volume = params
                    .approx_volume()
                    .expect("procedural params have a volume");
                let mass = (density * volume).clamp(MIN_MASS, MAX_MASS);
                let split = if unseen {
                    Split::TestUnseenCategory
                } else if held {
                    Split::TestSeenCategory
                } else {
                    Split::Train
                };
                specs.push(ObjectSpec {
                    category: Some(cat),
                    category_name: cat.name().to_string(),
                    instance: i,
                    name: format!("{}_{:04}", cat.name(), i),
                    params,
                    density,
                    mass,
                    friction,
                    split,
                });
            }
        }
        let mut user_counts: BTreeMap<&str, usize> = BTreeMap::new();
        for u in &config.user_meshes {
            if Category::from_name(&u.category_name).is_some() {
                return Err(ObjectError::InvalidConfig(format!(
                    "user mesh {:?}: category name {:?} collides with a procedural category",
                    u.path, u.category_name
                )));
            }
            if !(u.mass > 0.0 && u.mass.is_finite() && u.friction >= 0.0 && u.friction.is_finite())
            {
                return Err(ObjectError::InvalidConfig(format!(
                    "user mesh {:?}: mass {} kg must be positive and friction {} non-negative",
                    u.path, u.mass, u.friction
                )));
            }
            let count = user_counts.entry(u.category_name.as_str()).or_insert(0);
            let instance = *count;
            *count += 1;
            specs.push(ObjectSpec {
                category: None,
                category_name: u.category_name.clone(),
                instance,
                name: format!("{}_{:04}", u.category_name, instance),
                params: ShapeParams::UserMesh {
                    path: u.path.to_string_lossy().into_owned(),
                    scale: u.scale,
                },
                density: 0.0,
                mass: u.mass,
                friction: u.friction,
                split: u.split,
            });
        }
        Ok(ObjectLibrary {
            config: config.clone(),
            specs,
        })
    }

    /// Specs in `split`.
    pub fn split(&self, split: Split) -> impl Iterator<Item = &ObjectSpec> {
        self.specs.iter().filter(move |s| s.split == split)
    }

    /// The spec with the given name.
    pub fn get(&self, name: &str) -> Option<&ObjectSpec> {
        self.specs.iter().find(|s| s.name == name)
    }

    /// Number of specs.
    pub fn len(&self) -> usize {
        self.specs.len()
    }

    /// Whether the library is empty.
    pub fn is_empty(&self) -> bool {
        self.specs.is_empty()
    }

    /// SHA-256 over the content hashes of all specs in order.
    pub fn content_hash(&self) -> [u8; 32] {
        let mut c = Canon::new("objlib/library/v1");
        c.u64(self.specs.len() as u64);
        for s in &self.specs {
            c.bytes(&s.content_hash());
        }
        c.finish()
    }
}
