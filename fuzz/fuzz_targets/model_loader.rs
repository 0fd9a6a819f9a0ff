//! Fuzzes the `.pcm` model loader: any bytes must load or fail with an
//! error, never panic; a model that loads must classify any feature vector
//! and survive an encode/decode round trip unchanged.
#![no_main]

use libfuzzer_sys::fuzz_target;
use pepper_formats::model_file::ModelFile;

fuzz_target!(|data: &[u8]| {
    let Ok(file) = ModelFile::from_bytes(data) else {
        return;
    };
    let model = file.model();
    for x in [0.0, -1e9, 1e9, f64::NAN] {
        let c = model.classify(&[x; 12]);
        assert!((0.0..=1.0).contains(&c.certainty));
    }
    let again = ModelFile::from_bytes(&file.to_bytes()).expect("a valid model re-encodes");
    assert_eq!(again, file);
});
