//! Tests of the estimator controller with a small driver (rounds on Range within R_com).
use super::*;
