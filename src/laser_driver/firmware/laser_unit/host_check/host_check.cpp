// Runs laser_unit.ino on a PC against a transcript in the format of doc/PROTOCOL.md section 9, read
// from stdin: "<time_s> > <frame>" is fed to the serial input, "<time_s> ! <estop|interlock> <state>"
// sets the input pin, "<time_s> < ..." only lets the time pass. Time jumps to each line's stamp and
// the sketch's loop() runs there. Every byte the sketch sends goes to stdout.
#include "Arduino.h"

#include <iostream>
#include <sstream>
#include <string>

static unsigned long now_us = 0;
static int pin_levels[32] = {0};
static std::string serial_in;

unsigned long millis() { return now_us / 1000; }
unsigned long micros() { return now_us; }
int digitalRead(int pin) { return pin_levels[pin]; }
void digitalWrite(int pin, int value) { pin_levels[pin] = value; }

HostSerial Serial;
int HostSerial::available() { return static_cast<int>(serial_in.size()); }
int HostSerial::read() {
  int c = static_cast<unsigned char>(serial_in[0]);
  serial_in.erase(0, 1);
  return c;
}
void HostSerial::write(const uint8_t *data, int length) {
  std::cout.write(reinterpret_cast<const char *>(data), length);
}

#include "../laser_unit.ino"

int main() {
  pin_levels[INTERLOCK_PIN] = LOW;   // closed contact
  pin_levels[ESTOP_PIN] = LOW;       // released (normally closed)
  setup();
  std::string line;
  while (std::getline(std::cin, line)) {
    std::istringstream fields(line);
    double stamp;
    std::string direction, rest;
    if (!(fields >> stamp >> direction)) continue;
    std::getline(fields >> std::ws, rest);
    now_us = static_cast<unsigned long>(stamp * 1e6 + 0.5);
    loop();
    if (direction == ">") {
      serial_in = rest + "\n";
    } else if (direction == "!") {
      int pin = rest.rfind("estop", 0) == 0 ? ESTOP_PIN : INTERLOCK_PIN;
      bool high = rest == "estop pressed" || rest == "interlock open";
      pin_levels[pin] = high ? HIGH : LOW;
    }
    loop();
  }
  return 0;
}
