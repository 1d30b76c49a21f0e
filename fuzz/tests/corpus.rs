//! Every seed of the fuzz corpora (`fuzz/corpus/<target>/`) and every input that ever crashed a
//! target (`fuzz/regressions/<target>/`) runs through its harness in the ordinary test suite, so a
//! fixed crash stays fixed on every machine, with or without a fuzzer installed.

use std::alloc::{GlobalAlloc, Layout, System};
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};

/// The system allocator, remembering the largest single request: an input that makes a parser
/// reserve what a corrupted length says (gigabytes) is a failure here too, as it is under the
/// fuzzer's memory limit, even where the machine would overcommit and survive it.
struct LargestRequest;

static LARGEST: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for LargestRequest {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        LARGEST.fetch_max(layout.size(), Ordering::Relaxed);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        LARGEST.fetch_max(new_size, Ordering::Relaxed);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static ALLOCATOR: LargestRequest = LargestRequest;

/// Largest single allocation any harness may make (the fuzzer runs with a 2 GiB limit).
const MAX_REQUEST: usize = 256 << 20;

fn inputs(folder: &str, target: &str) -> Vec<std::path::PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join(folder)
        .join(target);
    let Ok(entries) = std::fs::read_dir(&dir) else {
        return Vec::new();
    };
    let mut files: Vec<_> = entries
        .map(|e| e.expect("readable corpus folder").path())
        .filter(|p| p.is_file())
        .collect();
    files.sort();
    files
}

#[test]
fn every_target_has_a_seed_corpus_of_real_files() {
    for target in unidex_fuzz::TARGETS {
        assert!(
            !inputs("corpus", target).is_empty(),
            "fuzz/corpus/{target}/ holds no seed"
        );
    }
}

#[test]
fn every_seed_and_every_past_crash_passes_its_harness() {
    let mut ran = 0;
    for target in unidex_fuzz::TARGETS {
        for folder in ["corpus", "regressions"] {
            for file in inputs(folder, target) {
                let data = std::fs::read(&file).expect("readable input");
                LARGEST.store(0, Ordering::Relaxed);
                let outcome = std::panic::catch_unwind(|| unidex_fuzz::run(target, &data));
                assert!(
                    matches!(outcome, Ok(true)),
                    "{target}: {} fails its harness",
                    file.display()
                );
                let largest = LARGEST.load(Ordering::Relaxed);
                assert!(
                    largest <= MAX_REQUEST,
                    "{target}: {} made one allocation of {largest} bytes",
                    file.display()
                );
                ran += 1;
            }
        }
    }
    assert!(ran >= unidex_fuzz::TARGETS.len());
}

#[test]
fn an_unknown_target_name_is_refused() {
    assert!(!unidex_fuzz::run("no_such_target", b""));
}
