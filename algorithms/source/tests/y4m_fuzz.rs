//! y4m input on hostile bytes: never a panic; every frame read has the
//! header's size.

use proptest::prelude::*;
use skelstream_source::y4m::{Reader, parse_header};

fn header_field() -> impl Strategy<Value = String> {
    prop_oneof![
        (0usize..40).prop_map(|w| format!("W{w}")),
        (0usize..40).prop_map(|h| format!("H{h}")),
        Just("W99999999999".to_string()),
        Just("F30:1".to_string()),
        Just("F0:0".to_string()),
        Just("Fx:y".to_string()),
        Just("Cmono".to_string()),
        Just("C420jpeg".to_string()),
        Just("C444".to_string()),
        Just("C411".to_string()),
        Just("Ip".to_string()),
        Just("Q".to_string()),
        "[ -~]{0,8}",
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(3000))]

    #[test]
    fn header_parsing_never_panics(fields in proptest::collection::vec(header_field(), 0..8)) {
        let line = format!("YUV4MPEG2 {}", fields.join(" "));
        if let Ok(h) = parse_header(line.as_bytes()) {
            prop_assert!(h.width >= 1 && h.height >= 1);
        }
    }

    #[test]
    fn streams_of_any_bytes_never_panic(
        fields in proptest::collection::vec(header_field(), 0..6),
        body in proptest::collection::vec(any::<u8>(), 0..3000),
        frame_markers in 0usize..4,
    ) {
        let mut s = format!("YUV4MPEG2 {}\n", fields.join(" ")).into_bytes();
        for _ in 0..frame_markers {
            s.extend_from_slice(b"FRAME\n");
            s.extend_from_slice(&body[..body.len() / 2]);
        }
        s.extend_from_slice(&body);
        if let Ok(mut r) = Reader::new(&s[..]) {
            let mut luma = vec![0u8; r.header.luma_bytes()];
            for _ in 0..8 {
                match r.next_frame(&mut luma) {
                    Ok(true) => prop_assert_eq!(luma.len(), r.header.width * r.header.height),
                    _ => break,
                }
            }
        }
    }
}
