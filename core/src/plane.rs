//! Exact incremental naive-plane recognition (first version; issue 3 brings COBA).
//! STUB: being written.
