//! The committed C header is exactly what cbindgen generates from `src/capi.rs`, so the header
//! can never drift from the ABI. Set `UPDATE_HEADER=1` to rewrite it.
#![allow(clippy::needless_range_loop)] // index-parallel numeric loops

use std::path::Path;

#[test]
fn committed_header_matches_cbindgen_output() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let config = cbindgen::Config::from_file(root.join("cbindgen.toml")).expect("cbindgen.toml");
    let bindings = cbindgen::Builder::new()
        .with_config(config)
        .with_src(root.join("src/capi.rs"))
        .generate()
        .expect("cbindgen");
    let mut generated = Vec::new();
    bindings.write(&mut generated);
    let generated = String::from_utf8(generated).unwrap();
    let path = root.join("include/unidex_runtime.h");
    if std::env::var_os("UPDATE_HEADER").is_some() {
        std::fs::write(&path, &generated).unwrap();
    }
    let committed = std::fs::read_to_string(&path).unwrap_or_default();
    assert!(
        generated.contains("unidex_controller_tick"),
        "header lacks the tick function"
    );
    assert_eq!(
        committed, generated,
        "include/unidex_runtime.h is stale: rerun with UPDATE_HEADER=1"
    );
}
