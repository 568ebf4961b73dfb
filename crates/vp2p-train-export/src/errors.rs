//! The module's exception, `Vp2pError`, and the conversion of the library's errors into it
//! (the whole error chain in one message).

use pyo3::create_exception;
use pyo3::exceptions::PyException;

use pyo3::prelude::*;

create_exception!(
    _native,
    Vp2pError,
    PyException,
    "An error of the vp2p library (bad input, unreadable file, invalid option)."
);

pub(crate) fn err<E: std::error::Error>(e: E) -> PyErr {
    let mut msg = e.to_string();
    let mut src = e.source();
    while let Some(s) = src {
        msg += &format!(": {s}");
        src = s.source();
    }
    Vp2pError::new_err(msg)
}

pub(crate) fn invalid(msg: impl Into<String>) -> PyErr {
    Vp2pError::new_err(msg.into())
}
