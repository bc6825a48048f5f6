//! Scenes shipped inside the binary, so `ecap-ecs scene fe_can.ron` works from any directory.

/// (file name relative to `scenes/`, text).
pub const SCENES: &[(&str, &str)] = &[
    ("fe_can.ron", include_str!("../scenes/fe_can.ron")),
    ("al_can.ron", include_str!("../scenes/al_can.ron")),
    ("mg_bare.ron", include_str!("../scenes/mg_bare.ron")),
    (
        "verification/segal.ron",
        include_str!("../scenes/verification/segal.ron"),
    ),
    (
        "verification/segal_noise.ron",
        include_str!("../scenes/verification/segal_noise.ron"),
    ),
    (
        "verification/oscillating_plate.ron",
        include_str!("../scenes/verification/oscillating_plate.ron"),
    ),
    (
        "verification/flyer.ron",
        include_str!("../scenes/verification/flyer.ron"),
    ),
    (
        "stress/rubber_rings.ron",
        include_str!("../scenes/stress/rubber_rings.ron"),
    ),
];

/// The shipped scene a name refers to: `fe_can`, `fe_can.ron`, `scenes/fe_can.ron`,
/// `verification/segal.ron` or `segal` all work.
pub fn find(name: &str) -> Option<(&'static str, &'static str)> {
    let n = name.trim_start_matches("./").trim_start_matches("scenes/");
    let with_ext = if n.ends_with(".ron") {
        n.to_string()
    } else {
        format!("{n}.ron")
    };
    SCENES
        .iter()
        .find(|(f, _)| *f == with_ext || f.rsplit('/').next() == Some(with_ext.as_str()))
        .copied()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_resolve() {
        assert_eq!(find("fe_can.ron").unwrap().0, "fe_can.ron");
        assert_eq!(find("fe_can").unwrap().0, "fe_can.ron");
        assert_eq!(
            find("scenes/verification/segal.ron").unwrap().0,
            "verification/segal.ron"
        );
        assert_eq!(find("segal").unwrap().0, "verification/segal.ron");
        assert!(find("nope.ron").is_none());
    }

    /// Every file under scenes/ is shipped, and every shipped scene matches its file.
    #[test]
    fn shipped_scenes_match_files() {
        let dir = crate::scene::scenes_dir();
        for (f, text) in SCENES {
            assert_eq!(std::fs::read_to_string(dir.join(f)).unwrap(), *text, "{f}");
        }
        let mut n = 0;
        for sub in ["", "verification", "stress"] {
            for e in std::fs::read_dir(dir.join(sub)).unwrap() {
                let p = e.unwrap().path();
                if p.extension().is_some_and(|x| x == "ron") {
                    n += 1;
                }
            }
        }
        assert_eq!(n, SCENES.len(), "a scene file is not in shipped::SCENES");
    }
}
