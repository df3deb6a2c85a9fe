navlab_add_plugin(square_mwm KIND env SOURCES square_mwm.cc TEST square_mwm_test.cc)
