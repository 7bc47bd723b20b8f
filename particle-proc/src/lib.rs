//! placeholder, replaced by the solver core
