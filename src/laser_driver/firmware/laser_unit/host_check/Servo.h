// Host stand-in for the Arduino Servo library (see Arduino.h).
#pragma once

class Servo {
 public:
  void attach(int) {}
  void writeMicroseconds(int) {}
};
