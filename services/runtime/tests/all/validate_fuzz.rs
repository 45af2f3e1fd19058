//! Every header a stage reads from shared memory, on any values: the check
//! never panics, and it accepts exactly the headers whose sizes a stage can
//! index without going out of its payload or its configured maximum.

use proptest::prelude::*;
use skelstream_protocol::{DistHeader, FrameHeader, Head, pixel};
use skelstream_runtime::validate;

fn dim() -> impl Strategy<Value = u32> {
    prop_oneof![0u32..70, Just(u32::MAX), any::<u32>()]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(5000))]

    #[test]
    fn frame_headers(
        (width, height, stride) in (dim(), dim(), dim()),
        format in prop_oneof![Just(pixel::MASK8), Just(pixel::GRAY8), any::<u32>()],
        len in prop_oneof![0usize..5000, any::<usize>()],
        max in prop_oneof![0usize..5000, Just(usize::MAX)],
    ) {
        let h = FrameHeader { head: Head::default(), width, height, stride, format };
        let ok = validate::frame(&h, len, max).is_ok();
        let (w, ht, s) = (width as u128, height as u128, stride as u128);
        let expected = (format == pixel::MASK8 || format == pixel::GRAY8)
            && w > 0 && ht > 0 && w * ht <= max as u128 && s >= w && s * ht == len as u128;
        prop_assert_eq!(ok, expected);
        if ok {
            // What a stage then does: index the last pixel of the last row.
            prop_assert!((ht - 1) * s + w <= len as u128);
        }
    }

    #[test]
    fn distmap_headers(
        (width, height) in (dim(), dim()),
        len in prop_oneof![0usize..5000, any::<usize>()],
        max in prop_oneof![0usize..5000, Just(usize::MAX)],
    ) {
        let h = DistHeader { width, height, ..DistHeader::default() };
        let ok = validate::distmap(&h, len, max).is_ok();
        let (w, ht) = (width as u128, height as u128);
        prop_assert_eq!(ok, w > 0 && ht > 0 && w * ht <= max as u128 && w * ht == len as u128);
    }
}
