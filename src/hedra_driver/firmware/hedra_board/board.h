// Top level of the firmware: setup and the main loop (called from hedra_board.ino).
#ifndef HEDRA_BOARD_H
#define HEDRA_BOARD_H

void board_setup();
void board_loop();

#endif  // HEDRA_BOARD_H
