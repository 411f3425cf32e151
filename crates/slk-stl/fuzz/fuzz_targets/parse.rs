//! Any text gives a formula or an error, never a panic; a parsed formula prints to text that
//! parses back to the same formula, and evaluates on a small trace without panicking.
#![no_main]

use libfuzzer_sys::fuzz_target;
use slk_stl::{Params, Trace, parse, robustness};

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    if let Ok(f) = parse(text) {
        let printed = f.to_string();
        assert_eq!(parse(&printed).as_ref(), Ok(&f), "{printed}");
        if f.horizon() < 1000 {
            let t = Trace::new([("p", vec![0.5, -1.0, 2.0]), ("v", vec![0.0, 1.0, 0.25])]).expect("valid trace");
            let _ = robustness(&f, &t, &Params::new().with("beta", 1.0));
        }
    }
});
