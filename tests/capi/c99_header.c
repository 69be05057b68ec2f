/* Compiled as strict C99 with -pedantic -Wall -Werror (tests/CMakeLists.txt): the public
 * header must stay plain C. */
#include <fitmat/fitmat.h>

int fitmat_c99_check(void) {
    fm_context_options c = FM_CONTEXT_OPTIONS_INIT;
    fm_fit_options f = FM_FIT_OPTIONS_INIT;
    fm_diagnose_options d = FM_DIAGNOSE_OPTIONS_INIT;
    fm_simulate_options s = FM_SIMULATE_OPTIONS_INIT;
    return (int)c.struct_size + (int)f.struct_size + (int)d.struct_size + (int)s.struct_size + FM_OK + FM_ERR_CANCELLED;
}
