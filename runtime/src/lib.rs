//! unidex-runtime: filled by the runtime issue.
#![cfg_attr(not(test), no_std)]
