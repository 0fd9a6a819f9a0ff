//! The `pepper-train` commands end to end on a synthetic feature CSV.
use std::path::Path;
use std::process::Command;

fn run(args: &[&str]) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_pepper-train"))
        .args(args)
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    (out.status.success(), text)
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn every_command_works_on_a_feature_csv() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let csv = d.join("synth.csv");
    let (ok, out) = run(&["synth", "--csv", s(&csv)]);
    assert!(ok, "{out}");
    // features: CSV in, identical CSV out.
    let csv2 = d.join("copy.csv");
    let (ok, out) = run(&["features", "--features", s(&csv), "--csv", s(&csv2)]);
    assert!(ok, "{out}");
    assert_eq!(std::fs::read(&csv).unwrap(), std::fs::read(&csv2).unwrap());
    // train + inspect.
    let model = d.join("red.pcm");
    let (ok, out) = run(&[
        "train",
        "--features",
        s(&csv),
        "--variety",
        "red",
        "--out",
        s(&model),
        "--trees",
        "40",
        "--move-times",
        "6,7,8,9,10",
    ]);
    assert!(ok, "{out}");
    assert!(out.contains("bytes"), "{out}");
    let (ok, out) = run(&["inspect", s(&model)]);
    assert!(ok, "{out}");
    assert!(
        out.contains("40 trees")
            && out.contains("variety      red")
            && out.contains("viewpoint 5  t_av 10.000 s"),
        "{out}"
    );
    // A corrupted model is refused with the file named.
    let mut b = std::fs::read(&model).unwrap();
    b[20] ^= 0x10;
    let bad = d.join("bad.pcm");
    std::fs::write(&bad, &b).unwrap();
    let (ok, out) = run(&["inspect", s(&bad)]);
    assert!(
        !ok && out.contains("bad.pcm") && out.contains("CRC-32 mismatch"),
        "{out}"
    );
    // evaluate with JSON.
    let json = d.join("eval.json");
    let (ok, out) = run(&[
        "evaluate",
        "--features",
        s(&csv),
        "--variety",
        "both",
        "--json",
        s(&json),
        "--trees",
        "20",
    ]);
    assert!(ok, "{out}");
    assert!(
        out.contains("Table 3 (red") && out.contains("Table 4 (yellow"),
        "{out}"
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["schema"], "pepper-evaluation-v1");
    assert_eq!(v["varieties"].as_array().unwrap().len(), 2);
    assert_eq!(v["varieties"][0]["methods"].as_array().unwrap().len(), 5);
    // sensitivity: figures and CSVs.
    let figs = d.join("figs");
    let (ok, out) = run(&[
        "sensitivity",
        "--features",
        s(&csv),
        "--variety",
        "yellow",
        "--out-dir",
        s(&figs),
        "--trees",
        "20",
        "--json",
        s(&d.join("sens.json")),
    ]);
    assert!(ok, "{out}");
    for f in [
        "figure8_yellow.png",
        "figure8_yellow.svg",
        "figure8_yellow.csv",
        "figure9_yellow.png",
        "figure9_yellow.csv",
    ] {
        assert!(figs.join(f).exists(), "{f}: {out}");
    }
    // repeatability.
    let (ok, out) = run(&[
        "repeatability",
        "--features",
        s(&csv),
        "--variety",
        "red",
        "--trees",
        "20",
    ]);
    assert!(ok, "{out}");
    assert!(
        out.contains("Table 5 (red") && out.contains("(n = 35)"),
        "{out}"
    );
    // A folder that is not a dataset: a clear error naming the file, not a panic.
    let (ok, out) = run(&["evaluate", "--dataset", s(d)]);
    assert!(
        !ok && out.contains("labels.csv") && !out.contains("panicked"),
        "{out}"
    );
    let (ok, out) = run(&[
        "train",
        "--features",
        s(&csv),
        "--variety",
        "red",
        "--out",
        s(&model),
        "--move-times",
        "1,2",
    ]);
    assert!(!ok && out.contains("needs 5 values"), "{out}");
}

#[test]
fn outputs_never_overwrite_inputs_or_land_in_a_dataset() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let csv = d.join("synth.csv");
    let (ok, out) = run(&["synth", "--csv", s(&csv)]);
    assert!(ok, "{out}");
    let before = std::fs::read(&csv).unwrap();
    let (ok, out) = run(&["features", "--features", s(&csv), "--csv", s(&csv)]);
    assert!(!ok && out.contains("this is the input"), "{out}");
    for (cmd, flag) in [("train", "--out"), ("evaluate", "--json")] {
        let (ok, out) = run(&[
            cmd,
            "--features",
            s(&csv),
            "--variety",
            "red",
            flag,
            s(&csv),
            "--trees",
            "2",
        ]);
        assert!(!ok && out.contains("this is the input"), "{cmd}: {out}");
    }
    assert_eq!(std::fs::read(&csv).unwrap(), before);
    // A dataset's labels.csv, whether or not the dataset is an input.
    let data = d.join("data");
    std::fs::create_dir_all(data.join("peppers")).unwrap();
    std::fs::write(data.join("labels.csv"), "keep me").unwrap();
    let (ok, out) = run(&[
        "features",
        "--dataset",
        s(&data),
        "--csv",
        s(&data.join("labels.csv")),
    ]);
    assert!(!ok && out.contains("inside the input folder"), "{out}");
    // The feature cache is refused there too, before any work.
    let cache = data.join("cache");
    let (ok, out) = run(&[
        "evaluate",
        "--dataset",
        s(&data),
        "--feature-cache",
        s(&cache),
    ]);
    assert!(
        !ok && out.contains("--feature-cache") && out.contains("inside the input folder"),
        "{out}"
    );
    assert!(!cache.exists());
    let (ok, out) = run(&["synth", "--csv", s(&data.join("labels.csv"))]);
    assert!(!ok && out.contains("inside the dataset"), "{out}");
    assert_eq!(std::fs::read(data.join("labels.csv")).unwrap(), b"keep me");
    // No temporary files are left beside the outputs.
    let names: Vec<String> = std::fs::read_dir(d)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(names.iter().all(|n| !n.contains(".tmp")), "{names:?}");
}

#[test]
fn bad_numbers_are_refused_with_their_flag_before_any_work() {
    for (flag, value) in [
        ("--c-robot", "nan"),
        ("--c-robot", "inf"),
        ("--c-robot", "-1"),
        ("--c-pepper", "-1"),
        ("--c-pepper", "0"),
        ("--c-false-mature", "nan"),
        ("--trees", "0"),
        ("--threads", "0"),
        ("--move-times", "1,2,3,4,1e300"),
    ] {
        let arg = format!("{flag}={value}");
        let (ok, out) = run(&["evaluate", "--features", "does-not-matter.csv", &arg]);
        assert!(!ok && out.contains(flag), "{flag} {value}: {out}");
        assert!(
            !out.contains("does-not-matter"),
            "{flag} {value}: checked first: {out}"
        );
    }
}

/// Issue 24: too few peppers of the variety asked for name the input, the
/// variety and the count, for every command that trains.
#[test]
fn too_few_peppers_name_the_file_and_the_variety() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let csv = d.join("synth.csv");
    let (ok, out) = run(&["synth", "--csv", s(&csv)]);
    assert!(ok, "{out}");
    let text = std::fs::read_to_string(&csv).unwrap();
    let header = text.lines().next().unwrap();
    let header_only = d.join("header-only.csv");
    std::fs::write(&header_only, format!("{header}\n")).unwrap();
    // Only red rows.
    let red_only = d.join("red-only.csv");
    let reds: Vec<&str> = text
        .lines()
        .skip(1)
        .filter(|l| l.split(',').nth(1) == Some("red"))
        .collect();
    assert!(!reds.is_empty());
    std::fs::write(&red_only, format!("{header}\n{}\n", reds.join("\n"))).unwrap();
    let model = d.join("m.pcm");
    for (file, variety) in [(&header_only, "red"), (&red_only, "yellow")] {
        let name = file.file_name().unwrap().to_str().unwrap();
        let (ok, out) = run(&[
            "train",
            "--features",
            s(file),
            "--variety",
            variety,
            "--out",
            s(&model),
        ]);
        assert!(
            !ok && out.contains(&format!(
                "{name}: 0 {variety} peppers in the main set (rows without a repetition), training needs at least 2"
            )),
            "{out}"
        );
        let (ok, out) = run(&["evaluate", "--features", s(file), "--variety", variety]);
        assert!(
            !ok && out.contains(&format!("{name}: 0 {variety} peppers"))
                && out.contains("leave-one-out needs at least 3"),
            "{out}"
        );
        let (ok, out) = run(&["repeatability", "--features", s(file), "--variety", variety]);
        assert!(
            !ok && out.contains(&format!("{name}: no {variety} repeatability records")),
            "{out}"
        );
    }
    assert!(!model.exists());
}

/// Issue 24: a board whose camera differs from the dataset's frames is
/// refused naming the board file, the dataset and both sizes.
#[test]
fn a_board_of_another_frame_size_names_both() {
    let dir = tempfile::tempdir().unwrap();
    let sim =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("../boards/sim.toml"))
            .unwrap();
    let board = dir.path().join("small.toml");
    std::fs::write(
        &board,
        sim.replace("width = 640", "width = 320")
            .replace("height = 480", "height = 240")
            .replace("ppx = 320.0", "ppx = 160.0")
            .replace("ppy = 240.0", "ppy = 120.0"),
    )
    .unwrap();
    let csv = dir.path().join("f.csv");
    let (ok, out) = run(&[
        "features",
        "--dataset",
        "sim:1",
        "--board",
        s(&board),
        "--no-feature-cache",
        "--csv",
        s(&csv),
    ]);
    assert!(
        !ok && out.contains(&format!(
            "sim:1 (rendered by the built-in boards/sim.toml camera): frame is 640x480 (307200 pixels), but the board profile {} has a 320x240 camera (76800 pixels)",
            board.display()
        )),
        "{out}"
    );
    assert!(!csv.exists());
}

/// Issue 24 §3: an output path holding a file of another kind (a model, a
/// dataset's labels, a PNG, a feature CSV where JSON goes) is refused before
/// any work, naming what it holds and leaving it as it was, unless
/// `--force`; a previous output of the same kind is replaced.
#[test]
fn outputs_over_files_of_another_kind_are_refused_unless_forced() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let csv = d.join("synth.csv");
    let (ok, out) = run(&["synth", "--csv", s(&csv)]);
    assert!(ok, "{out}");
    let model = d.join("m.pcm");
    let train = |out_path: &Path, force: bool| {
        let mut a = vec![
            "train",
            "--features",
            s(&csv),
            "--variety",
            "red",
            "--trees",
            "3",
            "--out",
            s(out_path),
        ];
        if force {
            a.push("--force");
        }
        run(&a)
    };
    let (ok, out) = train(&model, false);
    assert!(ok, "{out}");
    // Training again over the model: the same kind, replaced.
    let (ok, out) = train(&model, false);
    assert!(ok, "{out}");
    let model_bytes = std::fs::read(&model).unwrap();

    // The case: evaluate's JSON report over the model.
    let (ok, out) = run(&[
        "evaluate",
        "--features",
        s(&csv),
        "--variety",
        "red",
        "--trees",
        "3",
        "--json",
        s(&model),
    ]);
    assert!(
        !ok && out.contains(&format!(
            "{}: holds a model file (.pcm, magic `PEPM`), but this command writes a JSON document there; give another output path, or --force to replace it",
            model.display()
        )),
        "{out}"
    );
    assert!(!out.contains("folds"), "refused before any work: {out}");
    assert_eq!(std::fs::read(&model).unwrap(), model_bytes);

    // A model over a JSON report, a feature CSV over a dataset's labels, a
    // feature CSV over a PNG.
    let report = d.join("report.json");
    let (ok, out) = run(&[
        "evaluate",
        "--features",
        s(&csv),
        "--variety",
        "red",
        "--trees",
        "3",
        "--json",
        s(&report),
    ]);
    assert!(ok, "{out}");
    let (ok, out) = train(&report, false);
    assert!(
        !ok && out.contains("holds a JSON document, but this command writes a model file"),
        "{out}"
    );
    let labels = d.join("labels.csv");
    std::fs::write(
        &labels,
        "pepper_id,variety,class,mature,coloured_fraction,split,repetition\n",
    )
    .unwrap();
    let (ok, out) = run(&["synth", "--csv", s(&labels)]);
    assert!(
        !ok && out.contains("holds a dataset's labels.csv, but this command writes a feature CSV"),
        "{out}"
    );
    let png = d.join("figure8_red.png");
    std::fs::write(&png, b"\x89PNG\r\n\x1a\n\0\0\0\rIHDR").unwrap();
    let (ok, out) = run(&["features", "--features", s(&csv), "--csv", s(&png)]);
    assert!(
        !ok && out.contains("holds a PNG image, but this command writes a feature CSV"),
        "{out}"
    );
    // sensitivity: the figures' files are checked before any work, by kind.
    let figs = d.join("figs");
    std::fs::create_dir(&figs).unwrap();
    std::fs::copy(&csv, figs.join("figure9_red.svg")).unwrap();
    let (ok, out) = run(&[
        "sensitivity",
        "--features",
        s(&csv),
        "--variety",
        "red",
        "--trees",
        "3",
        "--out-dir",
        s(&figs),
    ]);
    assert!(
        !ok && out
            .contains("figure9_red.svg: holds a feature CSV, but this command writes an SVG image"),
        "{out}"
    );
    assert!(!figs.join("figure8_red.png").exists());
    // pool over a model.
    let (ok, out) = run(&["pool", s(&report), "--json", s(&model)]);
    assert!(!ok && out.contains("holds a model file"), "{out}");

    // --force replaces it.
    let (ok, out) = run(&[
        "evaluate",
        "--features",
        s(&csv),
        "--variety",
        "red",
        "--trees",
        "3",
        "--json",
        s(&model),
        "--force",
    ]);
    assert!(ok, "{out}");
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&model).unwrap()).unwrap();
    assert!(v.is_array() || v.is_object());
    // --force never lets an output replace an input.
    let (ok, out) = run(&[
        "features",
        "--features",
        s(&csv),
        "--csv",
        s(&csv),
        "--force",
    ]);
    assert!(!ok && out.contains("this is the input"), "{out}");
}

#[test]
fn transfer_trains_on_one_csv_classifies_another_and_pools_by_split() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (a, b) = (d.join("a.csv"), d.join("b.csv"));
    for (csv, seed) in [(&a, "7"), (&b, "8")] {
        let (ok, out) = run(&["synth", "--csv", s(csv), "--seed", seed]);
        assert!(ok, "{out}");
    }
    let json = d.join("transfer.json");
    let args = |json: &Path, extra: &[&str]| -> (bool, String) {
        let mut v = vec![
            "evaluate",
            "--train",
            s(&a),
            "--test",
            s(&b),
            "--variety",
            "red",
            "--trees",
            "20",
            "--json",
            s(json),
        ];
        v.extend_from_slice(extra);
        run(&v)
    };
    let (ok, out) = args(&json, &[]);
    assert!(ok, "{out}");
    assert!(out.contains("Transfer (red): trained on"), "{out}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["schema"], "pepper-transfer-v1");
    let red = &v["varieties"][0];
    // The synthetic red set: 69 main peppers, 15 of them validation; the
    // leave-one-out folds leave out each of the 54 others.
    assert_eq!(red["train_split"]["evaluation"]["n_test_peppers"], 54);
    assert_eq!(red["validation_split"]["evaluation"]["n_test_peppers"], 15);
    assert_eq!(red["loo"]["evaluation"]["n_test_peppers"], 54);
    // --no-loo leaves leave-one-out out; the transfer figures are the same.
    let quick = d.join("quick.json");
    let (ok, out) = args(&quick, &["--no-loo"]);
    assert!(ok, "{out}");
    let q: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&quick).unwrap()).unwrap();
    assert!(q["varieties"][0].get("loo").is_none());
    assert_eq!(
        q["varieties"][0]["train_split"]["evaluation"]["methods"],
        red["train_split"]["evaluation"]["methods"]
    );
    // pool --split picks the set; its counts are the report's.
    for (split, key) in [
        ("train", "train_split"),
        ("validation", "validation_split"),
        ("loo", "loo"),
    ] {
        let pooled = d.join(format!("pooled-{split}.json"));
        let (ok, out) = run(&["pool", s(&json), "--split", split, "--json", s(&pooled)]);
        assert!(ok, "{out}");
        let p: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&pooled).unwrap()).unwrap();
        let methods = &red[key]["evaluation"]["methods"];
        for (k, m) in p["varieties"][0]["methods"]
            .as_array()
            .unwrap()
            .iter()
            .enumerate()
        {
            let c = &methods[k]["confusion"];
            let want: Vec<u64> = ["tp", "fn", "tn", "fp"]
                .iter()
                .map(|f| c[f].as_u64().unwrap())
                .collect();
            assert_eq!(m["confusion"], serde_json::json!(want), "{split} {k}");
        }
    }
    // The same file twice is refused; so is --train with --dataset.
    let (ok, out) = run(&["evaluate", "--train", s(&a), "--test", s(&a)]);
    assert!(!ok && out.contains("both name"), "{out}");
    let (ok, out) = run(&[
        "evaluate",
        "--train",
        s(&a),
        "--test",
        s(&b),
        "--features",
        s(&a),
    ]);
    assert!(!ok && out.contains("cannot be used with"), "{out}");
    // The report never replaces an input.
    let (ok, out) = args(&a, &["--no-loo"]);
    assert!(!ok && out.contains("a.csv"), "{out}");
}
