//! Checks shared by the integration tests.

/// Asserts that of two networks' parameters (`Network::parameters` order, values in any
/// comparable form) every hidden-layer parameter is the same and the readout's rows (one per
/// output, `[outputs, last]`) differ, but those of the outputs `kept`, which are the same.
pub fn assert_only_the_readout_moved<T: PartialEq + std::fmt::Debug>(
    trained: &[(String, Vec<T>)],
    started: &[(String, Vec<T>)],
    kept: &[bool],
    context: &str,
) {
    assert_eq!(trained.len(), started.len(), "{context}");
    for ((parameter, trained), (_, started)) in trained.iter().zip(started) {
        if parameter.starts_with("readout") {
            let last = trained.len() / kept.len();
            for (output, keep) in kept.iter().enumerate() {
                let rows = (&trained[output * last..][..last], &started[output * last..][..last]);
                if *keep {
                    assert_eq!(rows.0, rows.1, "{context}: the readout of output {output} moved");
                } else {
                    assert_ne!(rows.0, rows.1, "{context}: the readout of output {output} trains");
                }
            }
        } else {
            assert_eq!(trained, started, "{context}: the hidden layers' {parameter} moved");
        }
    }
}
