//! Peak resident memory of this process, per stage of a run, from Linux's `/proc`.
//!
//! `VmHWM` in `/proc/self/status` is the most resident memory the process has had;
//! writing `5` to `/proc/self/clear_refs` resets it to the current size (Linux 4.0 on),
//! so the peak after a reset is the peak of the work since. Elsewhere both are
//! unavailable and the figures are simply absent.

/// The peak resident set since the process started or since the last
/// [`reset_peak`], in bytes; `None` where `/proc/self/status` has no `VmHWM`.
pub fn peak_resident_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    kib_field(&status, "VmHWM:").map(|kib| kib * 1024)
}

/// Resets the peak to the current resident size; false where the kernel refuses.
pub fn reset_peak() -> bool {
    std::fs::write("/proc/self/clear_refs", "5").is_ok()
}

/// The value of a `Name:   123 kB` line of a `/proc` status file, in KiB.
fn kib_field(status: &str, name: &str) -> Option<u64> {
    let line = status.lines().find(|l| l.starts_with(name))?;
    let mut words = line[name.len()..].split_whitespace();
    let value = words.next()?.parse().ok()?;
    (words.next() == Some("kB")).then_some(value)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_the_kib_field_and_refuses_other_units() {
        let status = "Name:\tx\nVmPeak:\t  5000 kB\nVmHWM:\t    1234 kB\nVmRSS:\t 1000 kB\n";
        assert_eq!(kib_field(status, "VmHWM:"), Some(1234));
        assert_eq!(kib_field("VmHWM:\t12 MB\n", "VmHWM:"), None);
        assert_eq!(kib_field("VmRSS:\t12 kB\n", "VmHWM:"), None);
    }

    #[test]
    fn a_large_touched_buffer_raises_the_peak() {
        let Some(before) = peak_resident_bytes() else {
            println!("no /proc/self/status VmHWM here: nothing to measure");
            return;
        };
        // 64 MiB written page by page is resident until dropped.
        let big = vec![1u8; 64 << 20];
        std::hint::black_box(&big);
        let after = peak_resident_bytes().unwrap_or(0);
        assert!(
            after >= before.max(64 << 20),
            "peak {before} -> {after} bytes"
        );
    }
}
