//! Missing Adroit assets are a typed error that names the file looked for,
//! the variable that points elsewhere and `scripts/setup.sh`. (Alone in its
//! test binary: it sets `TCL_ADROIT_ASSETS` for the whole process.)

use actor::{make_env, EnvError, EnvOptions};

#[test]
fn missing_assets_name_the_path_and_the_setup_script() {
    std::env::set_var(actor::mujoco::pen::ASSETS_ENV, "/nonexistent/adroit_hand");
    for (task, object) in [("pen", None), ("pen-touch", None), ("pen-touch", Some("hammer"))] {
        let options = EnvOptions { object: object.map(String::from), ..Default::default() };
        let err = make_env(task, &options).err().unwrap();
        assert!(matches!(err, EnvError::Unavailable { .. }), "{task}: {err:?}");
        let msg = err.to_string();
        for part in ["/nonexistent/adroit_hand/adroit_pen.xml", "scripts/setup.sh", "TCL_ADROIT_ASSETS", task] {
            assert!(msg.contains(part), "{task}: '{part}' missing from: {msg}");
        }
    }
}
