//! The model parser on hostile text: never a panic, and a model it accepts
//! is valid (finite numbers, parents before children, limits ordered).

use proptest::prelude::*;
use skelstream_model::Model;

/// Fragments a model file is made of, to build near-valid files.
fn fragment() -> impl Strategy<Value = String> {
    prop_oneof![
        Just("name = \"m\"\n".to_string()),
        Just("[base]\nposition = [320.0, 240.0]\nangle = 0.0\n".to_string()),
        Just("[[joint]]\nname = \"a\"\nkind = \"revolute\"\nlink = [60.0, 0.0]\n".to_string()),
        Just("[[joint]]\nname = \"b\"\nparent = \"a\"\nkind = \"prismatic\"\naxis = [1.0, 0.0]\nlink = [10.0, 0.0]\n".to_string()),
        Just("limits = [-90.0, 90.0]\n".to_string()),
        Just("limits = [90.0, -90.0]\n".to_string()),
        Just("initial = nan\n".to_string()),
        Just("initial = inf\n".to_string()),
        Just("initial = 1e308\n".to_string()),
        Just("link = [nan, 0.0]\n".to_string()),
        Just("axis = [0.0, 0.0]\n".to_string()),
        Just("parent = \"zz\"\n".to_string()),
        Just("[[effector]]\nname = \"h\"\njoint = \"a\"\noffset = [0.0, 0.0]\n".to_string()),
        Just("[[effector]]\nname = \"h\"\njoint = \"nope\"\n".to_string()),
        Just("unknown_key = 1\n".to_string()),
        "[ -~]{0,40}\n",
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(3000))]

    #[test]
    fn the_model_parser_never_panics_and_accepts_only_valid_models(
        parts in proptest::collection::vec(fragment(), 0..12)
    ) {
        let text: String = parts.concat();
        if let Ok(m) = Model::from_toml(&text) {
            for (i, j) in m.joints.iter().enumerate() {
                prop_assert!(j.parent.is_none_or(|p| p < i));
                prop_assert!(j.limits.0 <= j.limits.1);
                prop_assert!(j.initial.is_finite() && j.link.is_finite());
                prop_assert!(j.initial >= j.limits.0 && j.initial <= j.limits.1);
            }
            prop_assert!(m.effectors.iter().all(|e| e.joint < m.joints.len()));
        }
    }
}
