//! The task's vocabulary, shared by the data layer, the platform and the simulator
//! without any of them importing another: the balls, the parameters of one
//! toss-and-catch, and the Panda's published joint limits.

pub mod ball;
pub mod panda_limits;
pub mod params;

pub use ball::Ball;
pub use panda_limits::DOF;
pub use params::TaskParams;

#[cfg(test)]
mod tests {
    /// The layering this module exists for: nothing under `src/data` or the platform's
    /// perception (camera, calibration, ball tracker) names the simulator.
    #[test]
    fn the_data_layer_and_perception_do_not_import_the_simulator() {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
        let mut files = vec![
            root.join("platform/camera.rs"),
            root.join("platform/calibration.rs"),
            root.join("platform/ball_tracker.rs"),
            root.join("platform/ballistic.rs"),
        ];
        let mut dirs = vec![root.join("data")];
        while let Some(dir) = dirs.pop() {
            for entry in std::fs::read_dir(&dir).unwrap().flatten() {
                let path = entry.path();
                if path.is_dir() {
                    dirs.push(path);
                } else if path.extension().is_some_and(|e| e == "rs") {
                    files.push(path);
                }
            }
        }
        assert!(files.len() > 20, "{} files", files.len());
        for file in files {
            let text = std::fs::read_to_string(&file).unwrap();
            assert!(
                !text.contains("crate::sim"),
                "{} imports the simulator",
                file.display()
            );
        }
    }
}
