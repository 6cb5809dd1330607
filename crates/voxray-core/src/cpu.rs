//! What the CPU can run: the instruction sets the vector kernels need, detected once by the
//! standard library. Whether a run may use them is the caller's choice ([`crate::Kernels`]);
//! this module only says what is there.

/// Whether the CPU has AVX2 (the ray kernels' gathers).
pub fn has_avx2() -> bool {
    #[cfg(all(target_arch = "x86_64", feature = "simd"))]
    {
        std::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(all(target_arch = "x86_64", feature = "simd")))]
    {
        false
    }
}

/// Whether the CPU has POPCNT and BMI2 beside AVX2 (the marching-cubes mask kernels).
pub fn has_popcnt() -> bool {
    #[cfg(all(target_arch = "x86_64", feature = "simd"))]
    {
        has_avx2()
            && std::is_x86_feature_detected!("popcnt")
            && std::is_x86_feature_detected!("bmi2")
    }
    #[cfg(not(all(target_arch = "x86_64", feature = "simd")))]
    {
        false
    }
}

/// Whether the CPU has what the AVX-512 marching-cubes kernels need: AVX-512 F, BW, DQ,
/// VBMI, VBMI2 and VPOPCNTDQ, and GFNI.
pub fn has_avx512() -> bool {
    #[cfg(all(target_arch = "x86_64", feature = "simd"))]
    {
        has_popcnt()
            && std::is_x86_feature_detected!("avx512f")
            && std::is_x86_feature_detected!("avx512bw")
            && std::is_x86_feature_detected!("avx512dq")
            && std::is_x86_feature_detected!("avx512vbmi")
            && std::is_x86_feature_detected!("avx512vbmi2")
            && std::is_x86_feature_detected!("avx512vpopcntdq")
            && std::is_x86_feature_detected!("gfni")
    }
    #[cfg(not(all(target_arch = "x86_64", feature = "simd")))]
    {
        false
    }
}

/// For tests of vector kernels: whether the CPU has `feature` (so the test runs). Where it
/// does not, the test says so and returns; under `CI=true`, a CPU that has the feature while
/// this build compiled its kernels out fails the test instead, so that no CI run reports a
/// kernel test as passed that never ran.
#[cfg(test)]
pub(crate) fn test_can_run(feature: &str, present: bool) -> bool {
    if present {
        return true;
    }
    let ci = std::env::var("CI").is_ok_and(|v| v == "true");
    #[cfg(target_arch = "x86_64")]
    let cpu_has = match feature {
        "avx2" => std::is_x86_feature_detected!("avx2"),
        "avx512" => std::is_x86_feature_detected!("avx512f"),
        _ => false,
    };
    #[cfg(not(target_arch = "x86_64"))]
    let cpu_has = false;
    assert!(
        !(ci && cpu_has),
        "the CPU has {feature} but its kernels were compiled out: this test did not run"
    );
    eprintln!("no {feature} on this CPU: the {feature} kernels are not exercised here");
    false
}
