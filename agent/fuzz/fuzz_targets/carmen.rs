//! Any bytes as a CARMEN log, read to its end both strictly and skipping bad lines: errors are
//! fine, panics, hangs and runaway allocations are bugs.
#![no_main]

use agent::sense::carmen::CarmenReader;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    for skip in [false, true] {
        let reader = CarmenReader::new(data, "fuzz.clf").skip_bad_lines(skip);
        for record in reader.take(100_000) {
            if record.is_err() && !skip {
                break;
            }
        }
    }
});
