//! `--epipolar auto`'s rigidity verdict on real pairs of `../shared/data`, where the fitted F is
//! known to help or to hurt: Middlebury's Grove2 is static (F gains 11–14 %), Dimetrodon is not
//! one camera motion (F cost it 0.108 → 0.291 px EPE under the accurate preset, whose flow
//! measured 0.376 px on the test, just under the former bound of 0.38).

use epiflow::io::image::load_gray;
use epiflow::{Estimator, Preset, RefineConfig, Start};
use std::path::PathBuf;

fn middlebury(name: &str) -> Option<PathBuf> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data/middlebury").join(name);
    dir.is_dir().then_some(dir)
}

fn rigid(name: &str, preset: Preset) -> Option<bool> {
    let Some(dir) = middlebury(name) else {
        eprintln!("../shared/data/middlebury/{name} is absent: not checked");
        return None;
    };
    let (a, b) = (load_gray(&dir.join("frame10.png")).unwrap(), load_gray(&dir.join("frame11.png")).unwrap());
    let est = Estimator::with(RefineConfig::preset(preset), Start::network().unwrap()).unwrap();
    Some(est.solve(&a, &b).unwrap().report.rigid.expect("auto takes the rigidity test on a 584×388 pair"))
}

#[test]
fn a_static_scene_is_rigid_and_dimetrodon_is_not_under_any_preset() {
    for preset in [Preset::Default, Preset::Fast, Preset::Accurate] {
        if let Some(r) = rigid("Dimetrodon", preset) {
            assert!(!r, "Dimetrodon found rigid under {preset:?}");
        }
    }
    if let Some(r) = rigid("Grove2", Preset::Accurate) {
        assert!(r, "Grove2 not found rigid");
    }
}
