//! Choosing the backend: `auto` takes a hardware adapter and otherwise falls back to the CPU saying why, `gpu`
//! takes the software device too and fails without any adapter, `cpu` is the CPU; names parse and print.

use nevstereo_field::backend::gpu::select::{BackendChoice, Chosen, choose, is_software};
use nevstereo_field::backend::gpu::{self};

#[test]
fn choices_parse_and_print() {
    for (s, c) in [("auto", BackendChoice::Auto), ("cpu", BackendChoice::Cpu), ("GPU", BackendChoice::Gpu)] {
        assert_eq!(s.parse::<BackendChoice>().unwrap(), c);
        assert_eq!(c.to_string(), s.to_ascii_lowercase());
    }
    let e = "cuda".parse::<BackendChoice>().unwrap_err();
    assert_eq!(e, "unknown backend `cuda`: expected auto, cpu or gpu");
    assert_eq!(BackendChoice::default(), BackendChoice::Auto);
    #[derive(serde::Deserialize)]
    struct T {
        b: BackendChoice,
    }
    let t: T = toml::from_str("b = \"gpu\"").unwrap();
    assert_eq!(t.b, BackendChoice::Gpu);
}

#[test]
fn auto_takes_hardware_only_and_gpu_takes_any_adapter() {
    // the child run below hides the driver; there the adapter-less expectations are checked
    let hidden = std::env::var_os("NEVSTEREO_GPU_SELECT_CHILD").is_some();
    if hidden {
        let auto = choose(BackendChoice::Auto).unwrap();
        let Chosen::Cpu(why) = &auto else { panic!("auto chose a GPU without a driver") };
        assert!(why.contains("no GPU adapter found") && why.contains("using the CPU backend"), "{why}");
        let e = choose(BackendChoice::Gpu).err().expect("gpu without an adapter must fail");
        assert!(e.to_string().contains("no GPU adapter found"), "{e}");
        return;
    }
    assert!(matches!(choose(BackendChoice::Cpu).unwrap(), Chosen::Cpu(w) if w == "asked for"));
    let Some(g) = gpu::gpu_for_test("auto_takes_hardware_only_and_gpu_takes_any_adapter") else { return };
    let Chosen::Gpu(got) = choose(BackendChoice::Gpu).unwrap() else { panic!("gpu did not choose the adapter") };
    assert_eq!(got.info.name, g.info.name);
    match choose(BackendChoice::Auto).unwrap() {
        Chosen::Gpu(h) => assert!(!is_software(&h.info), "auto took the software adapter {}", h.info.name),
        Chosen::Cpu(why) => {
            assert!(is_software(&g.info), "auto refused the hardware adapter {}: {why}", g.info.name);
            assert!(why.contains(&g.info.name) && why.contains("software device"), "{why}");
            eprintln!("auto on {}: {why}", g.info.name);
        }
    }
    // without a driver: a child run of this test with the Vulkan ICDs hidden
    let out = std::process::Command::new(std::env::current_exe().unwrap())
        .args(["auto_takes_hardware_only_and_gpu_takes_any_adapter", "--exact", "--nocapture", "--test-threads=1"])
        .env("NEVSTEREO_GPU_SELECT_CHILD", "1")
        .env("VK_ICD_FILENAMES", "/nonexistent.json")
        .env("VK_DRIVER_FILES", "/nonexistent.json")
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stderr).to_string() + &String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "without a driver:\n{text}");
    assert!(text.contains("1 passed"), "{text}");
}
