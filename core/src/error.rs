//! The one error type of the core. Every fallible stage returns `Result<_, CoreError>`;
//! the Python bindings map each variant to one `facetize` exception class.

use thiserror::Error;

#[derive(Debug, Error, Clone, PartialEq, Eq)]
pub enum CoreError {
    /// Bad data handed to a stage (the message names what is wrong).
    #[error("{0}")]
    InvalidInput(String),
    /// An exact integer computation would have overflowed its type.
    #[error("integer overflow in {0}: the coordinates are too large for exact arithmetic")]
    Overflow(&'static str),
    /// The facet stage was given more planes than its arrangement can afford.
    #[error("{planes} planes exceed the arrangement limit of {limit}; use a coarser pitch or a thicker plane")]
    TooManyPlanes { planes: usize, limit: usize },
    /// The facet stage's local cell complex would outgrow its limit.
    #[error(
        "{planes} planes would cut more than {limit} cells; use a coarser pitch or a thicker plane"
    )]
    TooManyCells { planes: usize, limit: usize },
    /// A result failed its own consistency check (a bug, reported instead of returned).
    #[error("internal consistency check failed: {0}")]
    Internal(String),
}

pub type CoreResult<T> = Result<T, CoreError>;
