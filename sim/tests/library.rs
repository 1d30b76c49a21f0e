//! Spec generation: determinism, coverage, splits, sizes, mass and friction.

use std::collections::{BTreeMap, BTreeSet};
use std::time::Instant;

use unidex_sim::objects::*;

fn default_lib(seed: u64) -> ObjectLibrary {
    ObjectLibrary::generate(&LibraryConfig {
        seed,
        ..LibraryConfig::default()
    })
    .unwrap()
}

#[test]
fn same_seed_gives_identical_specs_and_hashes() {
    let a = default_lib(7);
    let b = default_lib(7);
    assert_eq!(a.specs, b.specs);
    for (x, y) in a.specs.iter().zip(&b.specs) {
        assert_eq!(x.content_hash(), y.content_hash());
    }
    assert_eq!(a.content_hash(), b.content_hash());
}

#[test]
fn different_seed_gives_different_specs() {
    let a = default_lib(7);
    let b = default_lib(8);
    assert_eq!(a.len(), b.len());
    assert_ne!(a.content_hash(), b.content_hash());
    // Nearly every individual instance changes, not just a few.
    let differing = a
        .specs
        .iter()
        .zip(&b.specs)
        .filter(|(x, y)| x.params != y.params)
        .count();
    assert!(
        differing > a.len() * 99 / 100,
        "only {differing} specs differ"
    );
}

#[test]
fn seeding_is_per_instance_not_per_iteration_order() {
    // Instance i of a category must not depend on how many instances are generated.
    let small = ObjectLibrary::generate(&LibraryConfig {
        seed: 3,
        instances_per_category: 10,
        ..LibraryConfig::default()
    })
    .unwrap();
    let big = default_lib(3);
    for s in &small.specs {
        let t = big.get(&s.name).unwrap();
        assert_eq!(s.params, t.params);
        assert_eq!(s.mass, t.mass);
        assert_eq!(s.friction, t.friction);
    }
}

#[test]
fn content_hash_changes_with_any_field() {
    let lib = default_lib(1);
    let s = lib.specs[0].clone();
    let h = s.content_hash();
    let mut t = s.clone();
    t.friction += 1e-6;
    assert_ne!(t.content_hash(), h);
    let mut t = s.clone();
    t.split = Split::TestSeenCategory;
    assert_ne!(t.content_hash(), h);
    let mut t = s.clone();
    t.instance += 1;
    assert_ne!(t.content_hash(), h);
    // Different specs of the whole library never collide.
    let all: BTreeSet<[u8; 32]> = lib.specs.iter().map(|s| s.content_hash()).collect();
    assert_eq!(all.len(), lib.len());
}

#[test]
fn at_least_3000_instances_over_20_categories() {
    let t = Instant::now();
    let lib = default_lib(0);
    let dt = t.elapsed();
    println!("generated {} specs in {:?}", lib.len(), dt);
    assert!(dt.as_secs_f64() < 1.0, "spec generation took {dt:?}");
    assert!(lib.len() >= 3000, "{} specs", lib.len());
    assert!(Category::ALL.len() >= 22);
    let mut per_cat: BTreeMap<Category, usize> = BTreeMap::new();
    for s in &lib.specs {
        *per_cat.entry(s.category.unwrap()).or_default() += 1;
        assert_eq!(s.params.category(), s.category);
        assert_eq!(s.name, format!("{}_{:04}", s.category_name, s.instance));
    }
    assert!(per_cat.len() >= 20);
    for c in Category::ALL {
        assert_eq!(per_cat.get(&c), Some(&140), "category {c:?}");
        assert_eq!(Category::from_name(c.name()), Some(c));
    }
    let names: BTreeSet<&str> = lib.specs.iter().map(|s| s.name.as_str()).collect();
    assert_eq!(names.len(), lib.len(), "names are unique");
}

#[test]
fn splits_are_non_empty_disjoint_and_respect_unseen_categories() {
    let lib = default_lib(0);
    let unseen: BTreeSet<Category> = Category::DEFAULT_UNSEEN.into_iter().collect();
    assert!(unseen.len() >= 4);
    let mut by_split: BTreeMap<Split, BTreeSet<&str>> = BTreeMap::new();
    for s in &lib.specs {
        by_split.entry(s.split).or_default().insert(&s.name);
        let cat = s.category.unwrap();
        if unseen.contains(&cat) {
            assert_eq!(s.split, Split::TestUnseenCategory, "{}", s.name);
        } else {
            assert_ne!(s.split, Split::TestUnseenCategory, "{}", s.name);
        }
    }
    let train = &by_split[&Split::Train];
    let seen = &by_split[&Split::TestSeenCategory];
    let unseen_set = &by_split[&Split::TestUnseenCategory];
    assert!(!train.is_empty() && !seen.is_empty() && !unseen_set.is_empty());
    assert!(
        train.is_disjoint(seen) && train.is_disjoint(unseen_set) && seen.is_disjoint(unseen_set)
    );
    assert_eq!(train.len() + seen.len() + unseen_set.len(), lib.len());
    assert_eq!(lib.split(Split::Train).count(), train.len());
    // Every seen category holds out round(0.15 * 140) = 21 instances.
    for c in Category::ALL.iter().filter(|c| !unseen.contains(c)) {
        let held = lib
            .specs
            .iter()
            .filter(|s| s.category == Some(*c) && s.split == Split::TestSeenCategory)
            .count();
        assert_eq!(held, 21, "{c:?}");
    }
}

#[test]
fn invalid_fraction_is_rejected() {
    let err = ObjectLibrary::generate(&LibraryConfig {
        test_instance_fraction: 1.5,
        ..LibraryConfig::default()
    })
    .unwrap_err();
    assert!(matches!(err, ObjectError::InvalidConfig(_)));
}

#[test]
fn every_instance_is_hand_sized_with_valid_mass_and_friction() {
    for seed in [0, 1, 2] {
        let lib = default_lib(seed);
        for s in &lib.specs {
            let e = s.params.extents().unwrap();
            let longest = e[0].max(e[1]).max(e[2]);
            assert!(
                (MIN_EXTENT..=MAX_EXTENT).contains(&longest),
                "{} longest extent {longest}",
                s.name
            );
            assert!(e.iter().all(|&v| v > 0.005), "{} extents {e:?}", s.name);
            assert!(
                (MIN_MASS..=MAX_MASS).contains(&s.mass),
                "{} mass {}",
                s.name,
                s.mass
            );
            assert!(
                (FRICTION_RANGE.0..=FRICTION_RANGE.1).contains(&s.friction),
                "{} friction {}",
                s.name,
                s.friction
            );
            assert!((DENSITY_RANGE.0..=DENSITY_RANGE.1).contains(&s.density));
        }
        // Grasp widths: the smallest extent of most objects is 3-10 cm-ish (<= 10 cm always).
        let mid = lib
            .specs
            .iter()
            .filter(|s| {
                let mut e = s.params.extents().unwrap();
                e.sort_by(f32::total_cmp);
                (0.02..=0.10).contains(&e[1])
            })
            .count();
        assert!(
            mid * 10 >= lib.len() * 8,
            "only {mid} objects have a graspable middle extent"
        );
    }
}
