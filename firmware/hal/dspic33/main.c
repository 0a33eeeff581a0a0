/* dsPIC33 entry point. Build with -DKINBOT_THESIS_MODE for the thesis protocol. */
#include "../../core/app.h"

int main(void)
{
    fw_config cfg;
#ifdef KINBOT_THESIS_MODE
    fw_config_default(&cfg, PROTO_MODE_THESIS);
#else
    fw_config_default(&cfg, PROTO_MODE_SAFE);
#endif
    app_init(&cfg);
    for (;;) {
        app_poll();
    }
}
