//! Goal clustering of UniDexFPM (sec. IV-A): every goal grasp becomes the point cloud of the hand at
//! the goal with the object in it (`sim::tasks::fpm::goal_cloud`, palm frame), the point-cloud
//! autoencoder of `geometry/` is fitted on the training goals' clouds, and K-Means on the codes
//! (`cluster/`, GeoClustering) splits the training goals into `N_clu` clusters, one PPO expert each.
//! Goals of the test splits get the nearest centre, as the mixture routes an unseen goal.
//!
//! `unidex goal-clusters --config C --out DIR` writes `clusters.json` (the clustering),
//! `assignment.json` (the cluster of every goal of `goals.json`, in file order), `encoder.safetensors`
//! (the fitted autoencoder) and `clusters.md` (sizes, categories and parts per cluster, the fit).

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use faer::Par;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use unidex_sim::hand::HandModel;
use unidex_sim::objects::{LibraryConfig, Split};
use unidex_sim::tasks::fpm::{goal_cloud, Goal};
use unidex_sim::{EnvConfig, VisionConfig, VisionScratch};

use crate::cluster::{Clustering, GeoClusteringConfig};
use crate::geometry::{AeConfig, PointCloudAe};
use crate::nn::save_checkpoint;
use crate::train::run_dir::write_atomic;
use crate::{Result, TrainError};

/// The config of `unidex goal-clusters` (TOML; every field but `goals` optional).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GoalClusterConfig {
    /// `goals.json` written by `unidex goals` (relative to the working directory).
    pub goals: PathBuf,
    /// Seed of the object library the goals were made on (`unidex goals`' `library_seed`).
    #[serde(default)]
    pub library_seed: u64,
    /// Instances per category of that library. Default 140.
    #[serde(default = "instances")]
    pub instances_per_category: usize,
    /// Clusters `N_clu` (one expert each). Default 20, the paper's.
    #[serde(default = "twenty")]
    pub n_clusters: usize,
    /// Seed of the K-Means draws. Default 1.
    #[serde(default = "one")]
    pub seed: u64,
    /// Worker threads. Default 2 (the result does not depend on it).
    #[serde(default = "two")]
    pub threads: usize,
    /// The autoencoder (its `points`: the first points of each goal's farthest-point sampled
    /// 1,024-point cloud). Default: 256 points, PointNet 256-128-64, decoder 256-256, 60 epochs.
    #[serde(default = "goal_ae")]
    pub ae: AeConfig,
}

fn instances() -> usize {
    LibraryConfig::default().instances_per_category
}
fn twenty() -> usize {
    20
}
fn one() -> u64 {
    1
}
fn two() -> usize {
    2
}
fn goal_ae() -> AeConfig {
    AeConfig {
        encoder: vec![256, 128, 64],
        epochs: 60,
        ..AeConfig::default()
    }
}

fn bad(source: &str, field: &str, message: impl Into<String>) -> TrainError {
    TrainError::Config {
        source_name: source.into(),
        field: field.into(),
        message: message.into(),
    }
}

impl GoalClusterConfig {
    /// Parses and checks a config; errors name the file and the field.
    pub fn from_toml_str(text: &str, source: &str) -> Result<Self> {
        let cfg: GoalClusterConfig =
            toml::from_str(text).map_err(|e| bad(source, "(toml)", e.to_string()))?;
        if cfg.n_clusters == 0 {
            return Err(bad(source, "n_clusters", "expected at least 1"));
        }
        if cfg.threads == 0 {
            return Err(bad(source, "threads", "expected at least 1"));
        }
        let ae = &cfg.ae;
        if ae.points == 0
            || ae.points > VisionConfig::default().num_points
            || ae.encoder.is_empty()
            || ae.epochs == 0
            || ae.batch == 0
        {
            return Err(bad(
                source,
                "ae",
                format!(
                    "expected 1 ≤ points ≤ {}, encoder widths, epochs ≥ 1 and batch ≥ 1",
                    VisionConfig::default().num_points
                ),
            ));
        }
        Ok(cfg)
    }

    /// Reads and checks a config file.
    pub fn from_toml_file(path: &Path) -> Result<Self> {
        Self::from_toml_str(&crate::error::read_text(path)?, &path.display().to_string())
    }
}

/// `assignment.json`: the cluster of every goal of `goals.json`, in file order.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GoalAssignment {
    /// Clusters.
    pub n_clusters: usize,
    /// Cluster of each goal (training goals: their K-Means cluster; the others: the nearest centre).
    pub cluster: Vec<usize>,
}

impl GoalAssignment {
    /// Reads `assignment.json` at `path`, checked against a goals file of `goals` goals.
    pub fn load(path: &Path, goals: usize) -> Result<Self> {
        let bytes = std::fs::read(path).map_err(|source| TrainError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let a: GoalAssignment = serde_json::from_slice(&bytes).map_err(|e| TrainError::RunDir {
            path: path.to_path_buf(),
            message: format!("not an assignment.json of `unidex goal-clusters`: {e}"),
        })?;
        if a.cluster.len() != goals || a.cluster.iter().any(|&c| c >= a.n_clusters) {
            return Err(TrainError::RunDir {
                path: path.to_path_buf(),
                message: format!(
                    "expected one cluster below {} for each of the {goals} goals of the goals file",
                    a.n_clusters
                ),
            });
        }
        Ok(a)
    }
}

/// What [`cluster_goals`] made.
#[derive(Clone, Debug)]
pub struct GoalClusters {
    /// The clustering of the training goals' codes.
    pub clustering: Clustering,
    /// The cluster of every goal.
    pub assignment: GoalAssignment,
    /// The fitted autoencoder.
    pub ae: PointCloudAe,
    /// Mean training Chamfer distance of each epoch (m²).
    pub curve: Vec<f64>,
    /// Mean Chamfer distance (m²) of the test goals' reconstructions (`None` without test goals).
    pub test_chamfer: Option<f64>,
}

/// Reads `goals.json` at `path`.
pub fn load_goals(path: &Path) -> Result<Vec<Goal>> {
    serde_json::from_str(&crate::error::read_text(path)?).map_err(|e| TrainError::RunDir {
        path: path.to_path_buf(),
        message: format!("not a goals.json of `unidex goals`: {e}"),
    })
}

/// The `points`-point cloud of every goal (flat `[goals · points · 3]`, palm frame), rendered in
/// parallel; the objects are built from the library of `cfg`.
pub fn goal_clouds(
    cfg: &GoalClusterConfig,
    source: &str,
    goals: &[Goal],
    model: &HandModel,
    points: usize,
) -> Result<Vec<f32>> {
    let objects =
        super::run::goal_objects(goals, cfg.library_seed, cfg.instances_per_category, source)?;
    // The physics `unidex goals` synthesised the goals with (only the hand's build reads it here).
    let physics = EnvConfig::default().physics;
    let vision = VisionConfig::default();
    let rows: Vec<Result<Vec<f32>>> = goals
        .par_iter()
        .map_init(VisionScratch::default, |scratch, g| {
            let object = &objects[&g.object];
            Ok(goal_cloud(
                model, &physics, object, g, &vision, points, scratch,
            )?)
        })
        .collect();
    let mut out = Vec::with_capacity(goals.len() * points * 3);
    for r in rows {
        out.extend(r?);
    }
    Ok(out)
}

/// Clusters `goals`: their clouds, the autoencoder fitted on the training goals', K-Means on the
/// training codes, every goal assigned (see the module docs).
pub fn cluster_goals(
    cfg: &GoalClusterConfig,
    source: &str,
    goals: &[Goal],
    model: &HandModel,
    par: Par,
) -> Result<GoalClusters> {
    let train: Vec<usize> = (0..goals.len())
        .filter(|&i| goals[i].split == Split::Train)
        .collect();
    if train.len() < cfg.n_clusters {
        return Err(bad(
            source,
            "n_clusters",
            format!(
                "{} clusters for {} training goals in {}",
                cfg.n_clusters,
                train.len(),
                cfg.goals.display()
            ),
        ));
    }
    let points = cfg.ae.points;
    let per = 3 * points;
    let clouds = goal_clouds(cfg, source, goals, model, points)?;
    let train_clouds: Vec<f32> = train
        .iter()
        .flat_map(|&i| clouds[i * per..(i + 1) * per].iter().copied())
        .collect();
    let mut ae = PointCloudAe::new(&cfg.ae);
    let curve = ae.fit(&train_clouds, &cfg.ae, par);
    let mut z = Vec::with_capacity(goals.len() * ae.latent());
    for chunk in clouds.chunks(64 * per) {
        z.extend_from_slice(ae.encode(chunk, par).as_slice());
    }
    let d = ae.latent();
    let z_train: Vec<f32> = train
        .iter()
        .flat_map(|&i| z[i * d..(i + 1) * d].iter().copied())
        .collect();
    let gc = GeoClusteringConfig {
        n_clusters: cfg.n_clusters,
        seed: cfg.seed,
        ..Default::default()
    };
    let (clustering, _) = Clustering::geo(&z_train, d, &gc)?;
    let cluster = (0..goals.len())
        .map(|i| clustering.assign(&z[i * d..(i + 1) * d]))
        .collect::<Result<Vec<usize>>>()?;
    let test: Vec<f32> = (0..goals.len())
        .filter(|&i| goals[i].split != Split::Train)
        .flat_map(|i| clouds[i * per..(i + 1) * per].iter().copied())
        .collect();
    let test_chamfer = (!test.is_empty()).then(|| ae.mean_chamfer(&test, par));
    Ok(GoalClusters {
        clustering,
        assignment: GoalAssignment {
            n_clusters: cfg.n_clusters,
            cluster,
        },
        ae,
        curve,
        test_chamfer,
    })
}

/// The summary table of `clusters.md`: per cluster its training and test goals, categories and
/// parts (training goals).
pub fn clusters_markdown(cfg: &GoalClusterConfig, goals: &[Goal], c: &GoalClusters) -> String {
    let mut s = String::new();
    let train = goals.iter().filter(|g| g.split == Split::Train).count();
    let _ = writeln!(
        s,
        "# Goal clusters (UniDexFPM sec. IV-A)\n\n{} clusters of the {train} training goals of \
         `{}` (K-Means on the autoencoder's {}-d codes of {}-point hand + object clouds in the palm \
         frame; seed {}); the {} test goals take the nearest centre. Autoencoder: {} epochs, mean \
         Chamfer distance {:.2e} m² on the training goals at the last epoch{}.\n\n\
         | cluster | training goals | test goals | categories (training goals) | parts (training goals) |\n\
         |---:|---:|---:|---|---|",
        cfg.n_clusters,
        cfg.goals.display(),
        c.ae.latent(),
        cfg.ae.points,
        cfg.seed,
        goals.len() - train,
        c.curve.len(),
        c.curve.last().copied().unwrap_or(f64::NAN),
        c.test_chamfer
            .map(|t| format!(", {t:.2e} m² on the test goals"))
            .unwrap_or_default()
    );
    for k in 0..cfg.n_clusters {
        let mut cats: BTreeMap<&str, usize> = BTreeMap::new();
        let mut parts: BTreeMap<String, usize> = BTreeMap::new();
        let (mut n_train, mut n_test) = (0, 0);
        for (g, &a) in goals.iter().zip(&c.assignment.cluster) {
            if a != k {
                continue;
            }
            if g.split == Split::Train {
                n_train += 1;
                *cats.entry(g.category.as_str()).or_default() += 1;
                *parts
                    .entry(format!("{} {}", g.category, g.part))
                    .or_default() += 1;
            } else {
                n_test += 1;
            }
        }
        let list = |m: Vec<(String, usize)>| {
            m.iter()
                .map(|(k, v)| format!("{k} ({v})"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        let _ = writeln!(
            s,
            "| {k} | {n_train} | {n_test} | {} | {} |",
            list(cats.into_iter().map(|(k, v)| (k.to_string(), v)).collect()),
            list(parts.into_iter().collect())
        );
    }
    s
}

/// Runs [`cluster_goals`] for `cfg` and writes its files into `out` (each through a temporary
/// name and a rename).
pub fn write_goal_clusters(
    cfg: &GoalClusterConfig,
    source: &str,
    model: &HandModel,
    out: &Path,
) -> Result<GoalClusters> {
    let goals = load_goals(&cfg.goals)?;
    let c = crate::train::with_threads(cfg.threads, |par| {
        cluster_goals(cfg, source, &goals, model, par)
    })??;
    std::fs::create_dir_all(out).map_err(|source| TrainError::Io {
        path: out.to_path_buf(),
        source,
    })?;
    c.clustering.save(&out.join("clusters.json"))?;
    let json = serde_json::to_vec(&c.assignment).expect("serialises");
    write_atomic(&out.join("assignment.json"), &json)?;
    let tmp = out.join("encoder.safetensors.tmp");
    save_checkpoint(&tmp, &c.ae, None, &cfg.ae, cfg.threads)?;
    std::fs::rename(&tmp, out.join("encoder.safetensors")).map_err(|source| TrainError::Io {
        path: out.join("encoder.safetensors"),
        source,
    })?;
    let md = clusters_markdown(cfg, &goals, &c);
    write_atomic(&out.join("clusters.md"), md.as_bytes())?;
    Ok(c)
}
