// An OpenIGTLink client built on the reference library (Debian's
// libopenigtlink-dev): connects to HOST PORT, receives every message until
// the server closes, unpacks each with the library's CRC check, and
// prints a JSON summary: per device the messages received and how many
// failed to unpack or their CRC; for the last lumenmesh_surface its point
// and polygon counts, its attribute, and its points (file OUT_POINTS, one
// "x y z" per line); the last status text.
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <map>
#include <string>
#include <unistd.h>

#include "igtlClientSocket.h"
#include "igtlMessageHeader.h"
#include "igtlPolyDataMessage.h"
#include "igtlStringMessage.h"

int main(int argc, char** argv) {
  if (argc < 4) {
    std::fprintf(stderr, "usage: receiver HOST PORT OUT_POINTS\n");
    return 2;
  }
  igtl::ClientSocket::Pointer socket = igtl::ClientSocket::New();
  int tries = 0;
  while (socket->ConnectToServer(argv[1], std::atoi(argv[2])) != 0) {
    if (++tries > 200) {
      std::fprintf(stderr, "receiver: cannot connect\n");
      return 1;
    }
    usleep(50000);
  }
  std::map<std::string, int> received, bad;
  int last_points = -1, last_polygons = -1, last_line_points = -1;
  std::string attribute, status;
  FILE* out = nullptr;
  for (;;) {
    igtl::MessageHeader::Pointer header = igtl::MessageHeader::New();
    header->InitPack();
    int r = socket->Receive(header->GetPackPointer(), header->GetPackSize());
    if (r != header->GetPackSize()) break;  // the server closed
    header->Unpack();
    std::string device = header->GetDeviceName();
    std::string type = header->GetDeviceType();
    received[device]++;
    if (type == "POLYDATA") {
      igtl::PolyDataMessage::Pointer m = igtl::PolyDataMessage::New();
      m->SetMessageHeader(header);
      m->AllocatePack();
      if (socket->Receive(m->GetPackBodyPointer(), m->GetPackBodySize()) != m->GetPackBodySize()) break;
      int c = m->Unpack(1);
      if (!(c & igtl::MessageHeader::UNPACK_BODY)) {
        bad[device]++;
        continue;
      }
      igtl::PolyDataPointArray::Pointer points = m->GetPoints();
      int n = points ? points->GetNumberOfPoints() : 0;
      if (device == "lumenmesh_surface") {
        last_points = n;
        last_polygons = m->GetPolygons() ? (int)m->GetPolygons()->GetNumberOfCells() : 0;
        attribute = m->GetNumberOfAttributes() > 0 ? m->GetAttribute(0)->GetName() : "";
        if (out) std::fclose(out);
        out = std::fopen(argv[3], "w");
        for (int i = 0; i < n; i++) {
          igtlFloat32 p[3];
          points->GetPoint(i, p);
          std::fprintf(out, "%.6f %.6f %.6f\n", p[0], p[1], p[2]);
        }
        std::fflush(out);
      } else {
        last_line_points = n;
      }
    } else if (type == "STRING") {
      igtl::StringMessage::Pointer m = igtl::StringMessage::New();
      m->SetMessageHeader(header);
      m->AllocatePack();
      if (socket->Receive(m->GetPackBodyPointer(), m->GetPackBodySize()) != m->GetPackBodySize()) break;
      int c = m->Unpack(1);
      if (!(c & igtl::MessageHeader::UNPACK_BODY)) {
        bad[device]++;
        continue;
      }
      status = m->GetString();
    } else {
      bad[device]++;
      socket->Skip(header->GetBodySizeToRead(), 0);
    }
  }
  if (out) std::fclose(out);
  std::printf("{\"received\": {");
  bool first = true;
  for (auto& kv : received) {
    std::printf("%s\"%s\": %d", first ? "" : ", ", kv.first.c_str(), kv.second);
    first = false;
  }
  std::printf("}, \"bad\": {");
  first = true;
  for (auto& kv : bad) {
    std::printf("%s\"%s\": %d", first ? "" : ", ", kv.first.c_str(), kv.second);
    first = false;
  }
  std::printf("}, \"surface_points\": %d, \"surface_polygons\": %d, \"centerline_points\": %d, "
              "\"attribute\": \"%s\", \"status\": \"%s\"}\n",
              last_points, last_polygons, last_line_points, attribute.c_str(), status.c_str());
  return 0;
}
