//! `unidex report` (issue 17) on the smoke configs: a pipeline run's report has its curve, its
//! success per split and per category, its clusters with their categories and every stage with its
//! env steps; a single run's report its curve and splits; the same folder always gives the same
//! `report.md`; a folder that is not a run is an error naming what is missing. The per-category
//! counts of `eval.json` add up to each split's episodes. The run's exported blob demonstrated
//! through the runtime into `RUN/demo` (`scripts/quick.sh`) appears in the report with the demo's
//! own counts, and a damaged `demo.json` is an error naming it.

use std::path::{Path, PathBuf};

mod common;
use common::{run_ok, unidex};

fn config(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("assets/configs")
        .join(name)
}

fn train(cfg: &str, out: &Path) {
    run_ok(
        unidex()
            .args(["train", "--config"])
            .arg(config(cfg))
            .arg("--out")
            .arg(out),
    );
}

fn report(run: &Path) -> String {
    run_ok(unidex().args(["report", "--run"]).arg(run));
    std::fs::read_to_string(run.join("report/report.md")).unwrap()
}

/// `unidex report --run run` failing: its stderr.
fn report_error(run: &Path) -> String {
    let out = unidex()
        .args(["report", "--run"])
        .arg(run)
        .output()
        .unwrap();
    assert!(!out.status.success());
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn assert_png(path: &Path) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert!(
        bytes.starts_with(b"\x89PNG\r\n\x1a\n") && bytes.len() > 1000,
        "{} is not a drawn PNG",
        path.display()
    );
}

/// Every split's per-category episode counts sum to its episodes.
fn assert_categories_add_up(run: &Path) -> usize {
    let eval: Vec<serde_json::Value> =
        serde_json::from_slice(&std::fs::read(run.join("eval.json")).unwrap()).unwrap();
    let mut rows = 0;
    for split in &eval {
        let cats = split["categories"].as_array().expect("per-category rows");
        let sum = |k: &str| cats.iter().map(|c| c[k].as_u64().unwrap()).sum::<u64>();
        assert_eq!(
            sum("episodes"),
            split["episodes"].as_u64().unwrap(),
            "{split}"
        );
        assert_eq!(
            sum("successes"),
            split["successes"].as_u64().unwrap(),
            "{split}"
        );
        rows += cats.len();
    }
    rows
}

#[test]
fn a_pipeline_report_shows_curves_splits_categories_clusters_and_stages() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("pipe");
    train("tiny-pipeline.toml", &run);
    assert!(assert_categories_add_up(&run) >= 3);
    let md = report(&run);
    for section in [
        "## Learning curve",
        "## Success per split",
        "## Success per category",
        "## Clusters",
        "## Stages",
        "## Generalists",
        "| train | box |",
        "| unseen categories | wedge |",
    ] {
        assert!(md.contains(section), "{section} missing:\n{md}");
    }
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(run.join("pipeline.json")).unwrap()).unwrap();
    for stage in manifest["stages"].as_array().unwrap() {
        let name = stage["name"].as_str().unwrap();
        assert!(
            md.contains(&format!("| `{name}` |")),
            "{name} missing:\n{md}"
        );
    }
    // The cluster rows: each cluster's tasks are listed by category and add up to its size.
    let clusters: Vec<&str> = md
        .lines()
        .skip_while(|l| !l.starts_with("## Clusters"))
        .filter(|l| l.starts_with("| 0 |") || l.starts_with("| 1 |"))
        .collect();
    assert_eq!(clusters.len(), 2, "{md}");
    for row in clusters {
        let cells: Vec<&str> = row.split('|').map(str::trim).collect();
        let size: usize = cells[2].parse().unwrap();
        let listed: usize = cells[3]
            .split(", ")
            .map(|c| {
                c.rsplit('(')
                    .next()
                    .unwrap()
                    .trim_end_matches(')')
                    .parse::<usize>()
                    .unwrap()
            })
            .sum();
        assert_eq!(size, listed, "{row}");
    }
    for png in ["curve.png", "splits.png", "categories.png"] {
        assert_png(&run.join("report").join(png));
    }
    assert_eq!(report(&run), md, "the same folder, the same report");
}

#[test]
fn a_single_run_report_and_a_folder_that_is_not_a_run() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("one");
    train("tiny.toml", &run);
    assert_categories_add_up(&run);
    let md = report(&run);
    assert!(md.contains("| kind | one PPO run |"), "{md}");
    assert!(
        md.contains("## Success per category") && !md.contains("## Stages"),
        "{md}"
    );
    assert_png(&run.join("report/curve.png"));
    assert!(!md.contains("through the runtime"), "{md}");

    // The exported blob through the runtime, as scripts/quick.sh runs it.
    let blob = run.join("policy.udx");
    run_ok(
        unidex()
            .args(["export", "--run"])
            .arg(&run)
            .arg("--out")
            .arg(&blob),
    );
    let printed = run_ok(
        unidex()
            .args(["demo", "--episodes", "2", "--policy"])
            .arg(&blob)
            .arg("--out")
            .arg(run.join("demo")),
    );
    let md = report(&run);
    assert!(
        md.contains("## The exported policy through the runtime"),
        "{md}"
    );
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(run.join("demo/demo.json")).unwrap()).unwrap();
    let splits = summary["splits"].as_array().unwrap();
    assert_eq!(splits.len(), 3, "{summary}");
    for s in splits {
        let (name, ok) = (
            s["split"].as_str().unwrap(),
            s["successes"].as_u64().unwrap(),
        );
        // The printed table and the report's row carry the same counts.
        let row = format!("| {name} | 2 | {ok} (");
        assert!(printed.contains(&row), "{row}: {printed}");
        assert!(md.contains(&row), "{row}: {md}");
        let record = s["record"].as_str().unwrap();
        assert!(run.join("demo").join(record).exists(), "{record}");
        assert!(md.contains(&format!("(../demo/{record})")), "{md}");
    }
    std::fs::write(run.join("demo/demo.json"), b"{\"policy\": 3}").unwrap();
    let err = report_error(&run);
    assert!(
        err.contains("demo.json") && err.contains("unidex demo"),
        "{err}"
    );

    let empty = dir.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    let err = report_error(&empty);
    assert!(
        err.contains("config.toml") && err.contains("not a run folder"),
        "{err}"
    );
}
