//! Puts `memory.x` where the linker finds it, and rebuilds when the model
//! named by `PEPPER_MODEL` changes.

use std::path::PathBuf;

fn main() {
    let out = PathBuf::from(std::env::var_os("OUT_DIR").expect("OUT_DIR"));
    std::fs::copy("memory.x", out.join("memory.x")).expect("copying memory.x");
    println!("cargo:rustc-link-search={}", out.display());
    println!("cargo:rerun-if-changed=memory.x");
    println!("cargo:rerun-if-env-changed=PEPPER_MODEL");
    match std::env::var("PEPPER_MODEL") {
        Ok(m) => println!("cargo:rerun-if-changed={m}"),
        Err(_) => panic!(
            "set PEPPER_MODEL to a .pcm model file (version 3), e.g. one written by `pepper-train train`"
        ),
    }
}
