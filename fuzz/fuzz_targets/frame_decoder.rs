//! Fuzzes the streaming frame decoder and the CAN reassembler: any bytes, cut
//! into chunks at fuzzer-chosen points, must never panic, the counters must add
//! up, and every decoded message must re-encode to a frame that decodes to it
//! (the same postcard bytes: a Classify naming a target stays tag 7, one
//! without stays tag 0). scripts/fuzz.sh seeds it with every golden frame.
#![no_main]

use libfuzzer_sys::fuzz_target;
use pepper_core::protocol::{FrameDecoder, Message, Reassembler, encode};

fuzz_target!(|data: &[u8]| {
    // The first byte picks the chunk length.
    let Some((&k, bytes)) = data.split_first() else {
        return;
    };
    let chunk = usize::from(k).max(1);
    let mut dec = FrameDecoder::new();
    let mut outcomes = 0u32;
    for part in bytes.chunks(chunk) {
        for r in dec.feed(part) {
            outcomes += 1;
            if let Ok(m) = r {
                let f = encode(&m).expect("a decoded message re-encodes");
                let mut again = FrameDecoder::new();
                let back = again.feed(&f).next();
                let Some(Ok(back)) = back else {
                    panic!("{m:?} re-encoded to a frame that does not decode: {back:?}");
                };
                // Bitwise (NaN payloads compare unequal as floats).
                assert_eq!(encode(&back).unwrap(), f, "{m:?}");
                if let (Message::Classify(a), Message::Classify(b)) = (&m, &back) {
                    assert_eq!(a.target.is_some(), b.target.is_some());
                }
            }
        }
    }
    let s = dec.stats();
    assert_eq!(outcomes, s.frames + s.dropped());
    // The same bytes as CAN frames of up to 8 bytes.
    let mut re = Reassembler::new();
    for piece in bytes.chunks((chunk % 9).max(1)) {
        let _ = re.push(piece);
    }
});
