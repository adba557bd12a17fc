/*
 * psta_oot_app.c -- the app layer's entry point. An out-of-tree controller is built as an
 * app (CONFIG_APP_ENABLE, app-config); the controller itself is psta_oot.c, called by the
 * stabilizer loop, so the app's task only sleeps (as the firmware's
 * examples/app_out_of_tree_controller does).
 */
#include "app.h"

#include "FreeRTOS.h"
#include "task.h"

#define DEBUG_MODULE "PSTAOOT"
#include "debug.h"

void appMain(void)
{
    DEBUG_PRINT("psta out-of-tree controller: select it with stabilizer.controller = 6\n");
    while (1) {
        vTaskDelay(M2T(2000));
    }
}
