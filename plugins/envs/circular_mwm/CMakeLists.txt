navlab_add_plugin(circular_mwm KIND env SOURCES circular_mwm.cc TEST circular_mwm_test.cc)
