//! Keeps Mesa's Vulkan device-select layer quiet on a machine without a display.
//!
//! Mesa installs an implicit Vulkan layer (`VK_LAYER_MESA_device_select`, with
//! `mesa-vulkan-drivers`) that asks the Wayland and X11 servers at every instance creation
//! which GPU drives the screen. Without a display it finds none, and libwayland-client
//! prints `error: XDG_RUNTIME_DIR is invalid or not set in the environment.` for every
//! probe: four such lines at the start of a pipeline run on a headless machine, which
//! read like a failure and are none. Where no display server can be reached and the user
//! has not asked the layer for anything, the commands switch it off for their own process
//! with the layer's own variable, `NODEVICE_SELECT=1`. It has nothing to select then, and
//! which adapter runs is xembody's choice in any case (`backend::gpu::context`).

use std::ffi::OsString;

/// Variables that name a display server; any one set means the layer may find a screen.
const DISPLAY_VARIABLES: [&str; 3] = ["XDG_RUNTIME_DIR", "WAYLAND_DISPLAY", "DISPLAY"];
/// Variables through which a user asks the layer for a device (or for no layer).
const LAYER_VARIABLES: [&str; 3] = ["MESA_VK_DEVICE_SELECT", "DRI_PRIME", "NODEVICE_SELECT"];

/// Sets `NODEVICE_SELECT=1` where [`quiet_layer_wanted`] says so. Call it first in
/// `main`, before any thread exists (the environment is process-wide).
pub(crate) fn quiet_device_select_without_display() {
    if quiet_layer_wanted(|name| std::env::var_os(name)) {
        std::env::set_var("NODEVICE_SELECT", "1");
    }
}

/// Whether no display variable is set (non-empty) and no layer variable is set at all,
/// reading the environment through `var`.
fn quiet_layer_wanted(var: impl Fn(&str) -> Option<OsString>) -> bool {
    let display = DISPLAY_VARIABLES
        .iter()
        .any(|name| var(name).is_some_and(|v| !v.is_empty()));
    let asked = LAYER_VARIABLES.iter().any(|name| var(name).is_some());
    !display && !asked
}

#[cfg(test)]
mod tests {
    use super::*;

    fn with(set: &[(&str, &str)]) -> bool {
        quiet_layer_wanted(|name| {
            set.iter()
                .find(|(n, _)| *n == name)
                .map(|(_, v)| OsString::from(v))
        })
    }

    #[test]
    fn only_a_headless_environment_that_asked_the_layer_nothing_switches_it_off() {
        assert!(with(&[]));
        assert!(with(&[("HOME", "/root"), ("DISPLAY", "")]));
        for display in DISPLAY_VARIABLES {
            assert!(!with(&[(display, "x")]), "{display} set");
        }
        for layer in LAYER_VARIABLES {
            assert!(!with(&[(layer, "")]), "{layer} set, even empty");
        }
    }
}
