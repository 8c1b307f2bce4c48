//! Checks shared by the integration tests.

/// Asserts that of two networks' parameters (`Network::parameters` order, values in any
/// comparable form) the readout differs and every hidden-layer parameter is the same.
pub fn assert_only_the_readout_moved<T: PartialEq + std::fmt::Debug>(
    trained: &[(String, Vec<T>)],
    started: &[(String, Vec<T>)],
    context: &str,
) {
    assert_eq!(trained.len(), started.len(), "{context}");
    for ((parameter, trained), (_, started)) in trained.iter().zip(started) {
        if parameter.starts_with("readout") {
            assert_ne!(trained, started, "{context}: the readout trains");
        } else {
            assert_eq!(trained, started, "{context}: the hidden layers' {parameter} moved");
        }
    }
}
