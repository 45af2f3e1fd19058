//! The pipeline config on hostile text: never a panic, and a config that
//! validates has every value in range.

use proptest::prelude::*;
use skelstream_runtime::PipelineConfig;

fn line() -> impl Strategy<Value = String> {
    prop_oneof![
        Just("[pipeline]\n".to_string()),
        Just("[source]\n".to_string()),
        Just("[launcher]\n".to_string()),
        Just("[metrics]\n".to_string()),
        Just("fps = nan\n".to_string()),
        Just("fps = inf\n".to_string()),
        Just("fps = 1e300\n".to_string()),
        Just("fps = 30.0\n".to_string()),
        Just("width = 0\n".to_string()),
        Just("width = 4294967295\n".to_string()),
        Just("height = 720\n".to_string()),
        Just("name = \"../etc\"\n".to_string()),
        Just("name = \"ok-name\"\n".to_string()),
        Just("threshold = 300\n".to_string()),
        Just("threshold = \"otsu\"\n".to_string()),
        Just("radius = -1.0\n".to_string()),
        Just("[launcher.stage.source]\ncpu = 0\n".to_string()),
        Just("[launcher.stage.skeleton]\ncpu = -7\n".to_string()),
        Just("addr = \"0.0.0.0:99999\"\n".to_string()),
        Just("interval_ms = 0\n".to_string()),
        Just("ipc_prefix = \"a/b\"\n".to_string()),
        "[a-z_]{1,12} = [0-9]{1,5}\n",
        "[ -~]{0,30}\n",
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(3000))]

    #[test]
    fn the_config_parser_never_panics_and_validates_ranges(
        lines in proptest::collection::vec(line(), 0..10)
    ) {
        let text: String = lines.concat();
        if let Ok(mut c) = PipelineConfig::from_toml(&text)
            && c.validate().is_ok() {
                let p = &c.pipeline;
                prop_assert!(p.fps.is_finite() && p.fps > 0.0);
                prop_assert!((16..=8192).contains(&p.width) && (16..=8192).contains(&p.height));
                prop_assert!(p.max_width >= p.width && p.max_height >= p.height);
                prop_assert!(skelstream_protocol::check_pipeline_name(&p.name).is_ok());
                prop_assert!(c.source.radius.is_finite() && c.source.radius > 0.0);
            }
    }
}
