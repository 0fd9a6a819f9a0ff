//! Puts `memory.x` where the linker finds it, rebuilds when the model named
//! by `PEPPER_MODEL` changes, and turns the golden frames' features
//! (`golden-frames.csv`, the feature CSV format of `pepper-train features`)
//! into Rust statics (`$OUT_DIR/golden_frames.rs`, included by
//! `src/inputs.rs`).

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The golden frames' features, beside this file.
const GOLDEN: &str = "golden-frames.csv";
/// Candidate viewpoints 1..=5 (`pepper_core::viewpoint::CANDIDATES`).
const CANDIDATES: usize = 5;
/// Features of a view (`pepper_core::model::N_FEATURES`); their names are
/// checked against `FEATURE_NAMES` at compile time (`src/inputs.rs`).
const N_FEATURES: usize = 12;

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
    println!("cargo:rerun-if-changed={GOLDEN}");
    let code = golden_frames(Path::new(GOLDEN)).unwrap_or_else(|e| panic!("{GOLDEN}: {e}"));
    std::fs::write(out.join("golden_frames.rs"), code).expect("writing golden_frames.rs");
}

/// One pepper of the golden file: its label and the rows the example uses.
#[derive(Default)]
struct Pepper {
    variety: String,
    mature: Option<bool>,
    /// Features by view set label (`0`, `0+1` .. `0+5`).
    views: BTreeMap<String, [f64; N_FEATURES]>,
    entropies: Option<[f64; CANDIDATES]>,
}

/// The Rust source of `GOLDEN_FEATURE_COLUMNS`, `GOLDEN_VARIETY` and
/// `GOLDEN_FRAMES` from the golden CSV (peppers in file order).
fn golden_frames(path: &Path) -> Result<String, String> {
    let mut reader = csv::Reader::from_path(path).map_err(|e| e.to_string())?;
    let header = reader.headers().map_err(|e| e.to_string())?.clone();
    let column = |name: &str| {
        header
            .iter()
            .position(|h| h == name)
            .ok_or_else(|| format!("no column `{name}` in the header"))
    };
    let (id_col, variety_col, mature_col) =
        (column("pepper_id")?, column("variety")?, column("mature")?);
    let (repetition_col, views_col) = (column("repetition")?, column("viewpoints")?);
    // The 12 features are the columns between `viewpoints` and `entropy_1`,
    // in the file's order (checked against the core's order at compile time).
    let first_entropy = column("entropy_1")?;
    let feature_cols: Vec<usize> = (views_col + 1..first_entropy).collect();
    if feature_cols.len() != N_FEATURES {
        return Err(format!(
            "{} columns between `viewpoints` and `entropy_1`, expected the {N_FEATURES} features",
            feature_cols.len()
        ));
    }
    let entropy_cols = (1..=CANDIDATES)
        .map(|i| column(&format!("entropy_{i}")))
        .collect::<Result<Vec<_>, _>>()?;

    let mut order: Vec<u32> = Vec::new();
    let mut peppers: BTreeMap<u32, Pepper> = BTreeMap::new();
    for (i, row) in reader.records().enumerate() {
        let line = i + 2;
        let row = row.map_err(|e| format!("line {line}: {e}"))?;
        let field = |c: usize| row.get(c).unwrap_or("");
        let number = |c: usize| -> Result<f64, String> {
            let s = field(c);
            match s.parse::<f64>() {
                Ok(x) if x.is_finite() => Ok(x),
                _ => Err(format!(
                    "line {line}, column `{}`: {s:?} is not a finite number",
                    &header[c]
                )),
            }
        };
        if !field(repetition_col).is_empty() {
            return Err(format!(
                "line {line}: a repeatability row; the golden frames are main-set shots"
            ));
        }
        let id: u32 = field(id_col)
            .parse()
            .map_err(|_| format!("line {line}, column `pepper_id`: not a pepper id"))?;
        let mature = match field(mature_col) {
            "true" => true,
            "false" => false,
            s => {
                return Err(format!(
                    "line {line}, column `mature`: {s:?} is not true or false"
                ));
            }
        };
        let mut features = [0.0; N_FEATURES];
        for (f, &c) in features.iter_mut().zip(&feature_cols) {
            *f = number(c)?;
        }
        let mut entropies = [0.0; CANDIDATES];
        for (e, &c) in entropies.iter_mut().zip(&entropy_cols) {
            *e = number(c)?;
        }
        if !peppers.contains_key(&id) {
            order.push(id);
        }
        let p = peppers.entry(id).or_default();
        if p.mature.is_some_and(|m| m != mature)
            || p.entropies.is_some_and(|e| e != entropies)
            || (!p.variety.is_empty() && p.variety != field(variety_col))
        {
            return Err(format!(
                "line {line}: pepper {id}'s variety, label or entropies differ from its earlier rows"
            ));
        }
        p.variety = field(variety_col).to_string();
        p.mature = Some(mature);
        p.entropies = Some(entropies);
        if p.views
            .insert(field(views_col).to_string(), features)
            .is_some()
        {
            return Err(format!(
                "line {line}: pepper {id} has a second row for viewpoints {}",
                field(views_col)
            ));
        }
    }
    if order.is_empty() {
        return Err("no golden frame".into());
    }

    let variety = peppers[&order[0]].variety.clone();
    let variety_path = match variety.as_str() {
        "red" => "Variety::Red",
        "yellow" => "Variety::Yellow",
        v => return Err(format!("pepper {}: unknown variety {v:?}", order[0])),
    };
    let mut code = String::new();
    let names: Vec<String> = feature_cols
        .iter()
        .map(|&c| format!("{:?}", &header[c]))
        .collect();
    writeln!(
        code,
        "/// The feature columns of `{GOLDEN}`, in the order read.\n\
         pub const GOLDEN_FEATURE_COLUMNS: [&str; N_FEATURES] = [{}];",
        names.join(", ")
    )
    .unwrap();
    writeln!(
        code,
        "/// The variety of every golden frame.\npub const GOLDEN_VARIETY: Variety = {variety_path};"
    )
    .unwrap();
    writeln!(
        code,
        "/// The golden frames, in the order of `{GOLDEN}`.\n\
         pub static GOLDEN_FRAMES: [GoldenFrame; {}] = [",
        order.len()
    )
    .unwrap();
    let array = |f: &[f64]| {
        let items: Vec<String> = f.iter().map(|x| format!("{x:?}")).collect();
        format!("[{}]", items.join(", "))
    };
    for id in &order {
        let p = &peppers[id];
        if p.variety != variety {
            return Err(format!(
                "pepper {id} is {}, pepper {} {variety}: the golden frames are of one variety",
                p.variety, order[0]
            ));
        }
        let view = |label: &str| {
            p.views
                .get(label)
                .map(|f| array(f))
                .ok_or_else(|| format!("pepper {id} has no row for viewpoints {label}"))
        };
        let pairs = (1..=CANDIDATES)
            .map(|j| view(&format!("0+{j}")))
            .collect::<Result<Vec<_>, _>>()?;
        writeln!(
            code,
            "    GoldenFrame {{ pepper_id: {id}, truth_mature: {}, view0: {}, pairs: [{}], entropies: {} }},",
            p.mature.unwrap_or_default(),
            view("0")?,
            pairs.join(", "),
            array(&p.entropies.unwrap_or_default()),
        )
        .unwrap();
    }
    code.push_str("];\n");
    Ok(code)
}
